"""The demo's pieces on a small synthetic log: every estimator runs and the tables say so."""
import numpy as np
import pytest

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


def _short_paper(tmp_path, until_s=0.4):
    """The paper scenario cut to ``until_s`` seconds, as a scenario file."""
    import yaml

    from vgraph.datasets.scenario import _scenario_dir

    data = yaml.safe_load((_scenario_dir() / "paper.yaml").read_text())
    data["name"] = "short-paper"
    data["maneuver"] = [{"until_s": until_s, "altitude_m": 120.0, "phi_deg": 0.0}]
    path = tmp_path / "short-paper.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_monte_carlo_table_is_the_mean_and_interval_of_the_seeds(tmp_path, monkeypatch):
    from vgraph.suite import runner
    from vgraph.suite.summary import t_quantile_975

    scenario = _short_paper(tmp_path)
    rows = demo.monte_carlo(tmp_path / "mc", scenario, noise_px=0.5, seeds=2,
                            dispatch="serial", progress=False)
    names = [n for n, _ in demo.MONTE_CARLO_ESTIMATORS]
    assert len(rows) == 2 * len(names) * 5 and all(r["status"] == "ok" for r in rows)
    assert {r["seed"] for r in rows} == {0, 1}
    table = demo.format_monte_carlo_table(rows, "Table 2 over 2 seeds")
    lines = table.splitlines()
    assert "over 2 noise seeds" in lines[1]
    j3 = [r["rms"] for r in rows if r["estimator"] == "j3" and r["quantity"] == "q"]
    mean, half = np.mean(j3), t_quantile_975(1) * np.std(j3, ddof=1) / np.sqrt(2)
    j3_rows = [line.split() for line in lines if line.startswith("J3 ")
               and line.split()[1][0].isdigit()]  # J3's own: RMS, bound, efficiency
    assert j3_rows[0][2] == f"{np.rad2deg(mean):.3f}±{np.rad2deg(half):.3f}"
    bound = [r["crlb"] for r in rows if r["estimator"] == "j3" and r["quantity"] == "q"]
    assert j3_rows[1][2].startswith(f"{np.rad2deg(np.mean(bound)):.3f}")
    # a second call finds every run finished: none runs again
    monkeypatch.setattr(runner, "run_task", lambda task: pytest.fail("ran again"))
    again = demo.monte_carlo(tmp_path / "mc", scenario, noise_px=0.5, seeds=2,
                             dispatch="serial", progress=False)
    assert [r["rms"] for r in again] == [r["rms"] for r in rows]


def test_demo_seed_options_are_checked(capsys):
    from vgraph.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["demo", "--seeds", "-1"])
    assert exc.value.code == 2 and "--seeds: must be zero or positive" in capsys.readouterr().err
    assert main(["demo", "--workers", "2", "--serial", "--out", "/nonexistent/x"]) == 2
    assert "--serial runs in this process" in capsys.readouterr().err
