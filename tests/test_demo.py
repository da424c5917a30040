"""The demo's pieces on a small synthetic log: every estimator runs and the tables say so."""
import numpy as np

from vgraph import demo


def test_run_case_and_tables(synthetic_log):
    log = synthetic_log(n_frames=15, n_points=60, noise_px=0.5)
    case = demo.run_case("small", log)
    assert set(case.estimates) == {label for label, *_ in demo.ESTIMATORS}
    for label, err in case.errors.items():
        assert err["p"]["n_used"] > 0 and np.isfinite(err["p"]["rms"]), label
        assert case.seconds[label] >= 0.0
    table = demo.format_error_table(case, demo.PAPER_TWO_NORM["noisy"], "Table 2")
    lines = table.splitlines()
    j3 = next(line for line in lines if line.startswith("J3  ") and "|" in line)
    # ours, then the paper's five numbers for J3
    assert j3.split("|")[1].split() == [f"{v:.4f}" for v in demo.PAPER_TWO_NORM["noisy"]["J3"]]
    ours = float(j3.split()[1])
    assert ours == round(case.errors["J3"]["p"]["norm2"], 4)
    cpu = demo.format_cpu_table([case], flight_s=0.5)
    assert "J3 smoother" in cpu and "9383.7" in cpu
