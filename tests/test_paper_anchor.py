"""The regression anchor: the paper's scenario gives the numbers it gave before any refactoring.

These values were recorded from the run at commit 52c692f (before the layered layout) and
must not move unless an issue says so. Since the law computes dsig from the same power as sig
(issue 25: p |z|^p / |z| in place of p |z|^(p-1), one ``pow`` for both) the last bits of the
run moved, so the anchor is a tolerance, not bits: settling times within one millisecond
(a sample of the log; the velocity's moved from 6.817 to 6.816 s), final errors to 1e-6
relative (they moved by 4e-10 and 7e-11), the torque peak to 1e-9 relative (unchanged), the
network and theory figures to 1e-12 relative."""
import pytest

# metrics.json of the paper's run at 52c692f
ANCHOR = {
    "settling_time_position": 6.504,
    "settling_time_velocity": 6.817,
    "settling_time_estimator": 10.386,
    "final_position_error": 2.5014722524474564e-06,
    "final_velocity_error": 0.005002944505222373,
    "final_estimator_error": 6.434306420999292e-10,
    "max_abs_torque": 665.3324515826774,
    "lambda_min_H": 0.18639349735166866,
    "rest_ratio_max": 0.8333333333333333,
    "epsilon_max_feasible": 0.8361702232815655,
    "bound_T1": 66.94651043927169,
    "bound_T_best": 1564.6730204615028,
}


@pytest.mark.parametrize("key", sorted(ANCHOR))
def test_the_paper_run_is_unchanged(paper_run, key):
    got, want = paper_run.metrics[key], ANCHOR[key]
    if key.startswith("settling_time"):
        assert got == pytest.approx(want, abs=1e-3 + 1e-12), key  # one log sample (1 ms), plus rounding
    elif key.startswith("final"):
        assert got == pytest.approx(want, rel=1e-6), key
    elif key.startswith("max_abs"):
        assert got == pytest.approx(want, rel=1e-9), key
    else:
        assert got == pytest.approx(want, rel=1e-12), key


def test_the_paper_run_keeps_its_schedule(paper_run):
    assert paper_run.metrics["rest_intervals"] == [[0.5, 2.0], [2.5, 3.5], [3.7, 4.7], [5.6, 6.3]]
    assert paper_run.metrics["complete"] is True
