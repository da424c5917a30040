"""The suite's ``crlb`` column and efficiency table (vgraph.suite with vgraph.bounds)."""
import numpy as np
import yaml

from vgraph import suite
from vgraph.suite import runner, summary
from vgraph.suite.entries import load_entry

#: 0.5 s at 30 Hz (16 frames), 120 points at 40-400 m, 0.3 px gaussian noise.
ENTRY = {
    "name": "tiny-bound", "duration_s": 0.5, "base": "synthetic",
    "synthetic": {"n_points": 120, "depth_range_m": [40.0, 400.0], "speed_m_s": 100.0,
                  "alpha_deg": 4.0, "beta_deg": 1.0, "rates_deg_s": [10.0, 5.0, -3.0]},
    "noise": {"px": 0.3, "kind": "gaussian"},
}


def test_suite_rows_carry_the_bound_and_the_summary_the_efficiency(tmp_path):
    """j3, mle (per-frame bound) and the smoother (posterior bound) on one seed: every crlb
    finite and positive; the smoother's rate bound below the per-frame one (its priors add
    information); no per-frame estimator beats the per-frame bound by a factor 2 (16 frames:
    one log's RMS scatters widely; 0.68-1.51 when written), the MLE within 1.6x of it in
    every quantity (0.73-1.47); the summary has an efficiency
    table with the MLE's row."""
    (tmp_path / "e.yaml").write_text(yaml.safe_dump(ENTRY))
    entry = load_entry(str(tmp_path / "e.yaml"))
    assert "mle" in suite.estimator_names() and "mle" in suite.default_estimators(quick=True)
    rows, counts = suite.run_suite([entry], [0], ("j3", "mle", "smoother"), tmp_path / "out",
                                   dispatch="serial", progress=False)
    assert counts["failed"] == 0
    by = {(r["estimator"], r["quantity"]): r for r in rows}
    for (est, q), r in by.items():
        assert np.isfinite(r["crlb"]) and r["crlb"] > 0, (est, q)
    for q in "pqr":
        assert by[("smoother", q)]["crlb"] < by[("mle", q)]["crlb"]
    for est in ("j3", "mle"):
        for q in runner.QUANTITY_NAMES:
            assert by[(est, q)]["rms"] / by[(est, q)]["crlb"] > 0.5, (est, q)
    assert all(by[("mle", q)]["rms"] / by[("mle", q)]["crlb"] < 1.6
               for q in runner.QUANTITY_NAMES)
    on_disk = suite.read_results(tmp_path / "out" / "results.csv")
    assert [r["crlb"] for r in on_disk] == [r["crlb"] for r in rows]
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "## Efficiency: RMS / CRLB" in text and "| tiny-bound | mle |" in text
    eff = by[("mle", "q")]["rms"] / by[("mle", "q")]["crlb"]
    assert f"| mle | q | 1 | {np.rad2deg(by[('mle', 'q')]['rms']):.3f} | " \
           f"{np.rad2deg(by[('mle', 'q')]['crlb']):.3f} | {eff:.2f} |" in text
    assert summary.TITLE in text
