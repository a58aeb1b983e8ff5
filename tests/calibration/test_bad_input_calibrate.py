"""irtrack-calibrate under hostile input: bad numbers, binary or absurd CSVs, options the demo
ignores, argparse errors: exit 2 with one line; the calibration and its JSON are written both
or neither, and Ctrl-C / SIGTERM write nothing."""

import signal

import pytest

from calibration import cli
from calibration.cli import main

DEMO = ["--demo", "--demo-frames", "200", "--no-progress", "-q"]


@pytest.mark.parametrize("extra, words", [
    (["--seed", "-1"], ["--seed -1: expected an integer >= 0"]),
    (["--demo-noise-px", "-1"], ["--demo-noise-px"]),
    (["--demo-noise-px", "nan"], ["--demo-noise-px"]),
    (["--demo-noise-px", "1e6"], ["0 to 10 px"]),
    (["--demo-frames", "0"], ["--demo-frames"]),
    (["--demo-frames", "1000000000"], ["1 to 100000"]),
    (["--demo-cameras", "100"], ["2 to 64"]),
    (["--min-shared", "0"], ["--min-shared"]),
    (["--outlier-px", "-1"], ["--outlier-px"]),
    (["--outlier-px", "nan"], ["--outlier-px"]),
    (["--wand-sigma-mm", "0"], ["--wand-sigma-mm"]),
    (["--ground", "g.csv"], ["--ground does not apply to --demo"]),
    (["--initial", "c.toml"], ["--initial does not apply to --demo"]),
    (["--max-frames", "10"], ["--max-frames does not apply to --demo"]),
    (["--noise-px", "1e300"], ["--noise-px 1e+300: expected at most 10 px"]),
    (["--wand-sigma-mm", "1e300"], ["--wand-sigma-mm", "at most 10 mm"]),
])
def test_bad_numbers_and_options_the_demo_ignores_are_one_line(tmp_path, one_line, extra,
                                                               words):
    assert main([*DEMO, "-o", str(tmp_path / "c.toml"), *extra]) == 2
    one_line(*words)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, words", [
    (["--bogus"], ["unrecognized arguments: --bogus", "--help"]),
    (["--seed", "x"], ["invalid int value", "--help"]),
    (["--demo-frames", "1e9"], ["invalid int value", "--help"]),
])
def test_argparse_errors_are_one_line(one_line, argv, words):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    one_line(*words)


BLOBS = ["--no-wand", "--focal-px", "2000", "--image-size", "2048x2048"]


@pytest.mark.parametrize("content, extra, words", [
    (b"\x89PNG\r\n\x1a\n" + bytes(range(256)), [], ["binary file"]),
    ("frame,camera,u_px,v_px\n0,cam0,1,2\n".encode("utf-16"), [], ["UTF-16"]),
    (b"frame,camera,u_px,v_px\n0,c\xe9m0,1,2\n", [], ["not UTF-8"]),
    ("frame,camera,u_px,v_px\n" + "".join(f"{i},cam{c},1e300,{i}\n" for i in range(40)
                                          for c in range(3)), [], ["up to 1e+300 px"]),
    ("frame,camera,u_px,v_px\n0,cam0,1,2\n0,cam1,1,2\n", ["--max-frames", "-3"],
     ["--max-frames -3"]),
    ("frame,camera,u_px,v_px\n0,cam0,1,2\n", ["--focal-px", "1e300"], ["--focal-px 1e300"]),
    ("frame,camera,u_px,v_px\n0,cam0,1,2\n", ["--image-size", "100000000x100000000"],
     ["at most 100000 px a side"]),
])
def test_bad_detection_files_are_one_line(tmp_path, one_line, content, extra, words):
    csv = tmp_path / "b.csv"
    csv.write_bytes(content if isinstance(content, bytes) else content.encode())
    assert main(["--detections", str(csv), *BLOBS, "-o", str(tmp_path / "c.toml"),
                 *extra]) == 2
    one_line(*words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.csv"]


@pytest.mark.medium
def test_a_failed_json_leaves_the_old_calibration(tmp_path, one_line, monkeypatch):
    """The calibration and its JSON are staged together: when the JSON cannot be written,
    the existing calibration is untouched and no temporary is left."""
    out = tmp_path / "c.toml"
    out.write_text("precious")

    def failing(doc):
        def write(tmp):
            raise OSError(28, "No space left on device")
        return write

    monkeypatch.setattr(cli, "json_writer", failing)
    assert main([*DEMO, "-o", str(out), "--json", str(tmp_path / "s.json")]) == 2
    one_line("No space left on device")
    assert out.read_text() == "precious" and sorted(p.name for p in tmp_path.iterdir()) == [
        "c.toml"]


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_or_sigterm_during_the_solve_writes_nothing(tmp_path, one_line, monkeypatch,
                                                           signum, status):
    def interrupted(*args, **kwargs):
        signal.raise_signal(signum)  # to this thread: handled at once
        for _ in range(1000):  # the handler runs between bytecodes
            pass
        raise AssertionError("the signal did not interrupt")

    monkeypatch.setattr(cli, "calibrate", interrupted)
    (tmp_path / "c.toml").write_text("precious")
    assert main([*DEMO, "-o", str(tmp_path / "c.toml"), "--json",
                 str(tmp_path / "s.json")]) == status
    one_line("nothing was written")
    assert [p.name for p in tmp_path.iterdir()] == ["c.toml"]
    assert (tmp_path / "c.toml").read_text() == "precious"


def _target(tmp_path, points) -> list[str]:
    """--target and --detections files: a target of `points` (n, 3) mm seen by two cameras
    (any pixels: the target is refused before a resection)."""
    t, d = tmp_path / "target.csv", tmp_path / "det.csv"
    t.write_text("point,x_mm,y_mm,z_mm\n" + "".join(
        f"{i},{x!r},{y!r},{z!r}\n" for i, (x, y, z) in enumerate(points)))
    d.write_text("frame,camera,u_px,v_px,point\n" + "".join(
        f"0,cam{c},{100 + 10 * i},{200 + c},{i}\n" for c in range(2) for i in range(len(points))))
    return ["--detections", str(d), "--target", str(t), "--focal-px", "auto", "--image-size",
            "1920x1080", "-o", str(tmp_path / "c.toml")]


@pytest.mark.parametrize("points, words", [
    ([(100.0 * i, 0.0, 0.0) for i in range(8)], ["the points lie on one line",
                                                 "span a plane"]),
    ([(100.0 * i, 50.0 * i, -20.0 * i) for i in range(8)], ["lie on one line"]),
    ([(1e300 * (i % 3), 1e300 * (i // 3), 1e300 * (i % 2)) for i in range(8)],
     ["coordinates up to 2e+300 mm", "in millimetres"]),
    ([(5.0, 5.0, 5.0)] * 8, ["every point is at one place"]),
])
def test_a_degenerate_target_is_refused_with_its_cause(tmp_path, one_line, points, words):
    """Issue 27: a collinear target ended in "translation has non-finite values", one at
    x 1e300 in an OpenCV traceback; now each is one line naming the cause and the fix."""
    assert main(_target(tmp_path, points)) == 2
    one_line(*words)


def test_negative_frame_numbers_are_refused(tmp_path, one_line):
    csv = tmp_path / "b.csv"
    csv.write_text("frame,camera,u_px,v_px\n0,cam0,1,2\n-3,cam1,1,2\n")
    assert main(["--detections", str(csv), *BLOBS, "-o", str(tmp_path / "c.toml")]) == 2
    one_line("line 3: frame -3 is negative", "renumber")


def test_duplicated_sightings_are_warned_about(tmp_path, caplog):
    from calibration.sightings import read_sightings_csv

    csv = tmp_path / "b.csv"
    csv.write_text("frame,camera,u_px,v_px,point\n0,cam0,1,2,0\n0,cam0,1,2,0\n0,cam1,1,2,0\n")
    with caplog.at_level("WARNING"):
        s = read_sightings_csv(csv)
    assert s.rejected["csv_duplicate_rows"] == 1
    assert "1 sighting(s) given twice" in caplog.text
    csv.write_text("frame,camera,u_px,v_px\n0,cam0,1,2\n0,cam0,1,2\n0,cam1,1,2\n")
    caplog.clear()
    with caplog.at_level("WARNING"):
        read_sightings_csv(csv)
    assert "1 blob row(s) given twice" in caplog.text
