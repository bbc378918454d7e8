"""The profile of a video's frames (fts_mj/media/profile.py, scripts/profile_video.py): every
stage of a frame is timed, and the figures add up."""
import pytest

import fts_mj
from fts_mj.media.profile import STAGES, profile_frames


@pytest.fixture(scope="module")
def run(paper):
    s = paper.replace({"sim.t_final": 0.5, "schedule.clip_to_run": True})
    return s, fts_mj.simulate(s).trajectory


@pytest.mark.parametrize("reference", [False, True])
def test_every_stage_of_a_frame_is_timed(run, reference):
    s, traj = run
    p = profile_frames(s, traj, width=160, height=120, frames=6, reference=reference)
    assert set(p["ms"]) == set(STAGES) and p["frames"] == 6
    assert p["total_ms"] == pytest.approx(sum(p["ms"].values()), rel=1e-12)
    # llvmpipe's own threads rasterise unless LP_NUM_THREADS=0: the wait for them may take no CPU
    assert all(p["ms"][k] > 0 for k in STAGES if k not in ("rasterise", "compose")), p["ms"]
    assert p["ms"]["rasterise"] >= 0
    if reference:  # the whole frame drawn, nothing pasted
        assert p["rect"] == 1.0 and p["ms"]["compose"] == 0.0
    else:
        assert 0 < p["rect"] < 1 and p["ms"]["compose"] > 0
