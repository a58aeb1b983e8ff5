"""irtrack-run's options of the literal law: --host-rate-hz, --rls-on, --kd-form (honoured on
imndi-paper with the model sensor, refused elsewhere) and --why-literal's multi-rate part."""

import json

import pytest

from irtrack.cli.run import main
from irtrack.closedloop.sweep.multirate import stability_rows


@pytest.mark.parametrize("argv, match", [
    (["--controller", "ff", "--kd-form", "implicit"], "applies to --controller imndi-paper"),
    (["--controller", "imndi-paper", "--host-rate-hz", "500"], "with --sensor model only"),
    (["--controller", "imndi-paper", "--sensor", "model", "--rls-on", "fresh"],
     "applies with --host-rate-hz"),
    (["--controller", "imndi-paper", "--sensor", "model", "--host-rate-hz", "30"],
     "expected 60"),
    (["--table", "--sensor", "model", "--kd-form", "implicit"], "does not apply to --table"),
])
def test_literal_options_are_refused_where_they_cannot_apply(argv, match, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err


@pytest.mark.slow
def test_host_rate_and_kd_form_take_effect(tmp_path):
    """The same case at 60 Hz explicit and at 500 Hz implicit gives other figures, and the
    JSON records the options."""
    runs = {}
    for name, extra in (("plain", []), ("host", ["--host-rate-hz", "500", "--rls-on", "fresh",
                                                 "--kd-form", "implicit"])):
        out = tmp_path / f"{name}.json"
        argv = ["--controller", "imndi-paper", "--sensor", "model", "--omega", "12",
                "--duration-s", "8", "--json", str(out), *extra]
        assert main(argv) == 0
        runs[name] = json.loads(out.read_text())
    assert runs["host"]["controller_options"] == {"host_rate_hz": 500.0, "rls_on": "fresh",
                                                  "kd_form": "implicit"}
    assert "controller_options" not in runs["plain"]
    assert runs["host"]["rms_mm"] != runs["plain"]["rms_mm"]


def test_stability_table_of_why_literal():
    rows = {(r["rate_hz"], r["kd_form"]): r for r in stability_rows()}
    assert not rows[60.0, "explicit"]["stable"] and not rows[500.0, "explicit"]["stable"]
    assert rows[60.0, "implicit"]["stable"] and rows[500.0, "implicit"]["stable"]
    assert rows[60.0, "explicit"]["spectral_radius"] == pytest.approx(1.738, abs=1e-3)
