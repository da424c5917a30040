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
    """j3, mle (per-frame bound) and the smoother (posterior bound) on three seeds: every crlb
    finite and positive; the smoother's rate bound below the per-frame one (its priors add
    information); averaged over the seeds, no per-frame estimator beats the per-frame bound
    by a factor 2 and the MLE is within 1.6x of it in every quantity (J3 0.70-1.83, the MLE
    0.61-1.10 when written). One 16-frame log's ratio scatters widely (0.43-2.91): its two end frames,
    whose one-sided flows have 3.6 times the noise, carry most of both RMS figures. The
    summary has an efficiency table with the MLE's row."""
    (tmp_path / "e.yaml").write_text(yaml.safe_dump(ENTRY))
    entry = load_entry(str(tmp_path / "e.yaml"))
    assert "mle" in suite.estimator_names() and "mle" in suite.default_estimators(quick=True)
    seeds = [0, 1, 2]
    rows, counts = suite.run_suite([entry], seeds, ("j3", "mle", "smoother"), tmp_path / "out",
                                   dispatch="serial", progress=False)
    assert counts["failed"] == 0
    by = {(r["seed"], r["estimator"], r["quantity"]): r for r in rows}
    for key, r in by.items():
        assert np.isfinite(r["crlb"]) and r["crlb"] > 0, key
    for seed in seeds:
        for q in "pqr":
            assert by[(seed, "smoother", q)]["crlb"] < by[(seed, "mle", q)]["crlb"]

    def efficiency(est, q):
        return np.mean([by[(s, est, q)]["rms"] / by[(s, est, q)]["crlb"] for s in seeds])

    for est in ("j3", "mle"):
        for q in runner.QUANTITY_NAMES:
            assert efficiency(est, q) > 0.5, (est, q)
    assert all(efficiency("mle", q) < 1.6 for q in runner.QUANTITY_NAMES)
    on_disk = suite.read_results(tmp_path / "out" / "results.csv")
    assert [r["crlb"] for r in on_disk] == [r["crlb"] for r in rows]
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "## Efficiency: RMS / CRLB" in text
    assert f"| tiny-bound | mle | {efficiency('mle', 'p'):.2f} ± " in text
    rms_q = np.rad2deg(np.mean([by[(s, "mle", "q")]["rms"] for s in seeds]))
    assert f"| mle | q | 3 | {rms_q:.3f} ± " in text
    assert f"| {efficiency('mle', 'q'):.2f} ± " in text
    assert summary.TITLE in text
