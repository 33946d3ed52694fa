"""Optional per-agent states (AgentTracks.states, codes into AGENT_STATES): validated, written, read back."""

import dataclasses

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from admemo.schema import ClipError, read_clips, write_clips
from admemo.schema.clip import AGENT_STATES
from admemo.schema.io import SCHEMA, clip_to_row
from tests.conftest import make_clip


def with_states(c, states):
    return dataclasses.replace(c, agents=dataclasses.replace(c.agents, states=states))


def _clip_with_agents():
    c = make_clip("st-1")
    assert c.agents.num >= 1, "conftest.make_clip has agents"
    return c


def test_states_round_trip_and_default_none(tmp_path):
    c = _clip_with_agents()
    a, t = c.agents.num, c.num_t
    st = np.zeros((a, t), np.int8)
    st[0, t // 2:] = AGENT_STATES.index("green")
    st[0, :t // 2] = AGENT_STATES.index("red")
    p = tmp_path / "s.parquet"
    write_clips(p, [with_states(c, st), make_clip("no-states")])
    back = list(read_clips(p))
    assert np.array_equal(back[0].agents.states, st) and back[0].agents.states.dtype == np.int8
    assert back[0].agents.state_names(0)[0] == "red" and back[0].agents.state_names(0)[-1] == "green"
    assert back[1].agents.states is None and back[1].agents.state_names(0) == ("",) * t


def test_files_without_the_states_column_still_read(tmp_path):
    c = _clip_with_agents()
    row = clip_to_row(c)
    row.pop("agent_states")
    old = pa.schema([f for f in SCHEMA if f.name != "agent_states"], metadata=SCHEMA.metadata)
    p = tmp_path / "old.parquet"
    pq.write_table(pa.Table.from_pylist([row], schema=old), p)
    (back,) = list(read_clips(p))
    assert back.agents.states is None and np.array_equal(back.agents.xyz_m, c.agents.xyz_m)


@pytest.mark.parametrize("bad, msg", [
    (lambda a, t: np.zeros((a, t + 1), np.int8), r"agents.states has shape"),
    (lambda a, t: np.full((a, t), 0.5), r"agents.states must hold integer codes"),
    (lambda a, t: np.full((a, t), len(AGENT_STATES), np.int8), r"agents.states\[0, 0\] = 4 is not a code"),
    (lambda a, t: np.full((a, t), -1, np.int8), r"agents.states\[0, 0\] = -1 is not a code"),
])
def test_bad_states_are_named(bad, msg):
    c = _clip_with_agents()
    with pytest.raises(ClipError, match=msg):
        with_states(c, bad(c.agents.num, c.num_t)).validate()
