"""The commands the README and docs/ show are real: each fenced `sh` command parses with its
tool's own parser (fast); the README's run as written, in order, from an empty folder, with
small sizes, and its Python block runs after them (slow); `make run` prints the README's
main-job table (slow).

What "small sizes" changes (the rest runs as written): irtrack-synth renders 3 morph frame sets
or 60 + 4 wand frame sets at 640 x 640 px; the demo calibration simulates 300 wand frames;
model-sensor runs of irtrack-run last 7 s at omega 12 (one seed of the grid with --table).
Parsed only, named in PARSE_ONLY with the reason: vision runs of irtrack-run (the make-run
test below runs the main one), the Dask sweep and its report, make targets.
"""

import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from ._console_scripts import SCRIPTS, main_of, parser_of

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]
EXTERNAL = {"rerun", ".venv/bin/rerun", "dask", "apt-get", "pip"}  # not ours to parse
PARSE_ONLY = {
    "irtrack-run": "a vision run (minutes; the make-run test runs the main one)",
    "irtrack-sweep": "a Dask cluster and its runs"
                     " (tests/irtrack/closedloop/sweep/test_sweep_dask.py)",
    "make": "the Makefile's own targets (make run: the make-run test)",
}


def fenced(path: Path, language: str) -> list[str]:
    """The text of each fenced block of `path` whose info string starts with `language`."""
    return re.findall(rf"^```{language}\b[^\n]*\n(.*?)^```", path.read_text(), re.S | re.M)


def commands(path: Path) -> list[list[str]]:
    """Each command of the `sh` blocks as argv (continuation lines joined, comments dropped)."""
    out = []
    for block in fenced(path, "sh"):
        for line in block.replace("\\\n", " ").splitlines():
            argv = shlex.split(line, comments=True)
            if argv:
                out.append(argv)
    return out


def make_targets() -> set[str]:
    return set(re.findall(r"^([\w.-]+):", (ROOT / "Makefile").read_text(), re.M))


def check_parses(argv: list[str]) -> None:
    tool = argv[0]
    if tool in SCRIPTS:
        with contextlib.redirect_stderr(io.StringIO()) as err:
            try:
                parser_of(tool).parse_args(argv[1:])
            except SystemExit as exc:
                pytest.fail(f"{shlex.join(argv)}: {err.getvalue().strip() or exc}")
    elif tool == "make":
        assert set(argv[1:]) <= make_targets(), shlex.join(argv)
    elif tool in ("python", "python3"):
        assert (ROOT / argv[1]).is_file(), shlex.join(argv)
    else:
        assert tool in EXTERNAL, f"{shlex.join(argv)}: not a tool of this project"


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_fenced_command_parses_with_its_tool(path):
    """Every command of the file's `sh` blocks parses with its console script's parser (an
    unknown option, a missing value or a bad choice would exit 2), or names a make target or
    a script that exists."""
    found = commands(path)
    for argv in found:
        check_parses(argv)
    if path == README:
        assert len(found) >= 12  # the tour's commands


def small(argv: list[str]) -> list[str] | None:
    """The README command with small sizes (module doc), or None to parse it only."""
    tool, args = argv[0], list(argv[1:])

    def put(option, value):
        if option in args:
            args[args.index(option) + 1] = value
        else:
            args.extend([option, value])

    if tool == "irtrack-synth":
        wand = "wand" in args
        put("--frames", "60" if wand else "3")
        put("--resolution", "640x640")
        if wand:
            put("--ground-frames", "4")
        return [tool, *args, "--quiet"]
    if tool == "irtrack-calibrate" and "--demo" in args:
        return [tool, *args, "--demo-frames", "300"]
    if tool == "irtrack-run" and "--sensor" in args and args[args.index("--sensor") + 1] == (
            "model"):
        put("--duration-s", "7")
        put("--omega", "12")
        if "--table" in args:
            put("--seeds", "1")
        return [tool, *args]
    if tool in PARSE_ONLY and not (tool == "irtrack-sweep" and args == ["--list"]):
        return None
    return [tool, *args]


@pytest.mark.slow
def test_the_readme_commands_run_in_order_and_its_python_block_after_them(tmp_path,
                                                                          monkeypatch):
    """From an empty folder, each README command (small sizes) exits 0, in order: the
    datasets, tracking with the error against the truth, both calibrations, model-sensor
    runs, the campaign list; then the Python block prints one line per frame set."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("IRTRACK_CACHE", str(tmp_path / "cache"))
    ran = []
    for argv in commands(README):
        check_parses(argv)
        command = small(argv)
        if command is None:
            continue
        assert main_of(command[0])(command[1:]) in (0, None), shlex.join(command)
        ran.append(command[0])
    assert ran.count("irtrack-synth") == 2 and ran.count("irtrack-track") == 2
    assert ran.count("irtrack-calibrate") == 2 and ran.count("irtrack-run") >= 3
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "calibration.toml").is_file()
    (block,) = fenced(README, "python")
    done = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 3 and all(re.match(rf"{k} \[(-?\d+\.\d+, ){{11}}-?\d+\.\d+\] \[",
                                            line) for k, line in enumerate(lines)), lines


def readme_main_job() -> dict[str, str]:
    """The README's main-job table: figure -> value text."""
    text = README.read_text()
    section = text.split("<!-- figures: loop -->", 1)[1].split("<!-- figures:", 1)[0]
    return dict(re.findall(r"^\| ([^|]+?) \| ([^|]+?) \|$", section, re.M))


@pytest.mark.slow
def test_make_run_prints_the_readme_main_job_table(tmp_path):
    """`irtrack-run` without arguments (what `make run` runs), its recording in a temporary
    cache that reuses the calibrations already made: the printed W_b, L_b, RMS and vision z
    error are the README's main-job table's (3 decimals, 4 for the z error)."""
    from irtrack.io.user_cache import calibration_dir

    cache = tmp_path / "cache"
    cache.mkdir()
    calibration_dir().mkdir(parents=True, exist_ok=True)
    (cache / "calibration").symlink_to(calibration_dir(), target_is_directory=True)
    done = subprocess.run([str(Path(sys.executable).parent / "irtrack-run")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=1800,
                          env={**os.environ, "IRTRACK_CACHE": str(cache)})
    assert done.returncode == 0, done.stderr
    out = done.stdout
    w_b, l_b, rms = re.search(r"W_b (\S+) mm\s+L_b (\S+) mm .*RMS (\S+) mm", out).groups()
    z_err = re.search(r"vision z error vs truth \(RMS, all / controlled\)\s+(\S+) /", out)[1]
    table = readme_main_job()
    assert table["RMS tracking error [mm]"] == rms
    assert table["W_b / L_b [mm]"] == f"{w_b} / {l_b}"
    assert table["vision z error vs truth, RMS [mm]"] == z_err
    assert list(cache.glob("runs/*.rrd"))
