"""The part registries (fts_mj/parts.py): one list of kinds, read by the scenario schema."""
import typing

import pytest

import fts_mj
from fts_mj.errors import ScenarioError
from fts_mj.parts import LEADER, LOSS
from fts_mj.scenario import LeaderConfig, LinksConfig


@pytest.mark.parametrize("registry, cls, name", [(LOSS, LinksConfig, "loss"), (LEADER, LeaderConfig, "kind")])
def test_the_schema_allows_exactly_the_registered_kinds(registry, cls, name):
    """The key's Literal is the registry's kinds, each kind's factory imports, and any other
    value is refused in one line naming the key and the kinds."""
    hint = typing.get_type_hints(cls)[name]
    assert typing.get_args(hint) == registry.kinds
    for kind in registry.kinds:
        assert callable(registry.factory(kind))
    paper = fts_mj.load_scenario()
    with pytest.raises(ScenarioError) as err:
        paper.replace({registry.key: "nonesuch"})
    text = str(err.value)
    assert "\n" not in text and registry.key in text and "nonesuch" in text
    assert all(repr(k) in text for k in registry.kinds)


def test_a_registered_leader_is_the_one_a_run_follows(paper):
    """leader.kind builds its registry's class; the sine leader's series is its formula."""
    import numpy as np

    from fts_mj.model.leader import RampLeader, SineLeader
    from fts_mj.simulation import Leader

    assert type(Leader(paper, 2)) is RampLeader
    s = paper.replace({"leader.kind": "sine", "leader.offset": [0.1, 0.2], "leader.amplitude": [0.5, 0.4],
                       "leader.frequency": [0.2, 0.1], "leader.phase": [0.0, 1.0]})
    lead = Leader(s, 2)
    assert type(lead) is SineLeader
    t = np.array([0.0, 0.7])
    x0, xd0 = lead.series(t)
    w = 2 * np.pi * np.array([0.2, 0.1])
    np.testing.assert_allclose(x0, [0.1, 0.2] + np.array([0.5, 0.4]) * np.sin(np.outer(t, w) + [0.0, 1.0]), rtol=1e-15)
    np.testing.assert_allclose(xd0, np.array([0.5, 0.4]) * w * np.cos(np.outer(t, w) + [0.0, 1.0]), rtol=1e-15)
    with pytest.raises(ScenarioError, match="leader.offset"):
        Leader(s, 3)
