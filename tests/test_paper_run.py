"""``robosmc paper`` end to end on a short horizon: files, columns, and traceable numbers."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

import robosmc
from robosmc._version import dependency_versions
from robosmc.cli import main
from robosmc.experiments.claims import VERDICT_WORDS
from robosmc.experiments.paper import FIGURE_START, PAPER_CONTROLLERS, PAPER_STARTS
from robosmc.experiments.paper_run import CSV_COLUMNS, PAPER_TABLE2, start_key
from robosmc.metrics import TABLE_METRICS, UNITS
from robosmc.outdir import LOCK, MANIFEST
from robosmc.progress import Progress

T_SHORT = 1.2  # [s] long enough to score the estimate (after 1 s), short enough to be fast
EXPECTED_COLUMNS = (
    "q0_1,q0_2,controller,joint,rms,l2,iae,itae,iae_sum,itae_sum,tau_rms,tau_max,chattering,"
    "chatter_hf,chatter_tv"
)


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    rc = main(["paper", "--out", str(out), "--t-final", str(T_SHORT), "--no-refine", "--quiet"])
    assert rc == 0
    return out


def _rows(out):
    with open(out / "table2.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_writes_every_output(paper_out):
    names = {p.name for p in paper_out.iterdir() if p.name not in (MANIFEST, LOCK)}
    expected = {"table2.csv", "metrics.json", "report.md"} | {f"fig{k}.png" for k in range(2, 10)}
    assert names == expected
    for k in range(2, 10):
        assert (paper_out / f"fig{k}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # no staging folder is left beside the output
    assert not [p for p in paper_out.parent.iterdir() if p.name.startswith(".out.tmp")]


def test_csv_has_exact_columns_and_sixteen_rows(paper_out):
    text = (paper_out / "table2.csv").read_text(encoding="utf-8")
    assert text.splitlines()[0] == EXPECTED_COLUMNS
    assert ",".join(CSV_COLUMNS) == EXPECTED_COLUMNS
    rows = _rows(paper_out)
    assert len(rows) == 16
    assert {r["controller"] for r in rows} == set(PAPER_CONTROLLERS)
    assert {r["joint"] for r in rows} == {"1", "2"}
    starts = {(float(r["q0_1"]), float(r["q0_2"])) for r in rows}
    assert starts == set(PAPER_STARTS)
    for r in rows:
        assert all(math.isfinite(float(r[m])) for m in TABLE_METRICS)


@pytest.mark.parametrize(("controller", "q0"), [("stismc", FIGURE_START), ("smc", (0.2, 2.0))])
def test_csv_numbers_are_the_summary_of_the_paper_scenario(paper_out, controller, q0):
    sc = robosmc.paper_scenario(controller, q0).replace(**{"sim.t_final": T_SHORT})
    expected = robosmc.metrics.summary(robosmc.simulate(sc))
    rows = [
        r
        for r in _rows(paper_out)
        if r["controller"] == controller and (float(r["q0_1"]), float(r["q0_2"])) == q0
    ]
    assert [r["joint"] for r in rows] == ["1", "2"]
    for m in TABLE_METRICS:
        got = np.array([float(r[m]) for r in rows])
        np.testing.assert_allclose(got, expected[m], rtol=1e-12, atol=0.0, err_msg=m)


def test_metrics_json_nesting_config_and_claims(paper_out):
    data = json.loads((paper_out / "metrics.json").read_text(encoding="utf-8"))
    assert data["version"] == robosmc.__version__
    assert data["versions"] == dependency_versions()  # numba, Pinocchio, MuJoCo …
    assert data["t_final"] == T_SHORT
    assert data["dt"] == 1e-4
    assert data["n_samples"] == round(T_SHORT / 1e-4) + 1
    rows = _rows(paper_out)
    for q0 in PAPER_STARTS:
        key = start_key(q0)
        assert set(data["metrics"][key]) == set(PAPER_CONTROLLERS)
        for c in PAPER_CONTROLLERS:
            sc = data["scenarios"][key][c]
            assert sc["controller"]["name"] == c
            assert sc["initial"]["q0"] == list(q0)
            assert sc["sim"]["t_final"] == T_SHORT
            # the scenario dict is complete: it rebuilds the very scenario
            assert robosmc.config.scenario_from_dict(sc).to_dict() == sc
            for j in ("1", "2"):
                nested = data["metrics"][key][c][j]
                (row,) = [
                    r
                    for r in rows
                    if r["controller"] == c
                    and r["joint"] == j
                    and (float(r["q0_1"]), float(r["q0_2"])) == q0
                ]
                for m in TABLE_METRICS:
                    assert nested[m] == float(row[m])
        err = data["metrics"][key]["stismc"]["1"]["d_hat_error_rms"]
        assert err is not None and err > 0.0
        assert data["estimate"][key]["d_hat_error_rms"][0] == err
    assert data["refinement"] is None
    assert set(data["paper_literal"]["controllers"]) == set(PAPER_CONTROLLERS)
    ids = {c["id"] for c in data["claims"]}
    assert ids == {
        "ranking",
        "minimum_torque",
        "chattering",
        "estimation",
        "which_start",
        "l2_rms_ratio",
    }
    assert data["paper_table2"]["values"]["stismc"]["1"]["rms"] == PAPER_TABLE2["stismc"][1]["rms"]
    assert data["metrics_units"] == UNITS
    report = (paper_out / "report.md").read_text(encoding="utf-8")
    for claim in data["claims"]:  # the report states each verdict that metrics.json records
        assert claim["verdict"] in VERDICT_WORDS
        assert f"*{VERDICT_WORDS[claim['verdict']]}.* {claim['text']}" in report
        assert all(f"    - {line}" in report for line in claim["evidence"])


def test_experiments_take_the_version_from_package_metadata():
    import importlib.metadata
    import inspect

    from robosmc.experiments import paper_run, single

    assert robosmc.__version__ == importlib.metadata.version("robosmc")
    for module in (paper_run, single):
        assert "from robosmc import" not in inspect.getsource(module)


def test_report_has_tables_figures_and_statements(paper_out):
    report = (paper_out / "report.md").read_text(encoding="utf-8")
    for k in range(2, 10):
        assert f"(fig{k}.png)" in report
    for key in (start_key(q) for q in PAPER_STARTS):
        assert key in report
    assert "0.0923" in report and "0.039" in report  # the paper's CTC and Proposed RMS e1
    assert "dt-refinement" in report and "Skipped" in report
    assert "paper_literal" in report
    assert "not self-consistent" in report  # the paper's Proposed row breaks l2 = rms sqrt(n)
    assert "chattering" in report.lower() and "dt = 0.0001 s" in report


def test_quiet_prints_only_the_table(tmp_path, capsys):
    out = tmp_path / "p"
    main(["paper", "--out", str(out), "--t-final", "0.3", "--no-refine", "--quiet"])
    captured = capsys.readouterr()
    assert captured.err == ""
    assert "stismc" in captured.out and "Table 2" in captured.out
    data = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    # before 1 s nothing is scored: the estimate error is absent, not a NaN in the JSON
    assert data["metrics"][start_key(FIGURE_START)]["stismc"]["1"]["d_hat_error_rms"] is None


def test_bad_horizon_writes_nothing(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["paper", "--out", str(out), "--t-final", "-1", "--quiet"]) == 2
    assert "sim.t_final" in capsys.readouterr().err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize(
    ("stream", "enabled", "shows_notes"),
    [(_Terminal(), True, True), (io.StringIO(), True, False), (_Terminal(), False, False)],
    ids=["terminal", "pipe", "quiet"],
)
def test_progress_bar_only_on_a_terminal_and_nothing_when_quiet(stream, enabled, shows_notes):
    with Progress("robosmc paper", 2, enabled=enabled, stream=stream) as log:
        log.say("status line")
        log.advance(note="first run")
        log.advance(note="second run")
    assert log.completed == 2
    text = stream.getvalue()
    assert ("status line" in text) is enabled
    assert ("first run" in text and "2/2" in text) is shows_notes
