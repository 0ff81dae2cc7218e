"""A streamed run (keep=False): the record goes block by block to on_block and the run holds
only a few blocks, whatever its length; the blocks put together are the kept record."""
import numpy as np
import pytest

from twin.sim.engine import Options, Simulation, SimulationError, simulate
from twin.core.profile import SpeedProfile

QUIET = Options(progress=False)


def streamed(run):
    blocks = []
    out = run(lambda block, i0, i1: blocks.append((block, i0, i1)))
    return out, blocks


def test_the_streamed_blocks_are_the_kept_record(machine):
    m = machine.with_effects({"ump": {"scale": 1.3}})
    # 2400 rpm: 125 samples a revolution, so a keyphasor pulse falls at each block's start
    kept = simulate(m, ["ump"], rpm=2400, duration=1.0, settle=0.1, options=QUIET)
    out, blocks = streamed(lambda f: simulate(m, ["ump"], rpm=2400, duration=1.0, settle=0.1, options=QUIET,
                                              on_block=f, keep=False))
    assert len(out) == 0 and out.meta["complete"]
    assert [(i0, i1) for _, i0, i1 in blocks] == [(i, min(i + 1250, 5000)) for i in range(0, 5000, 1250)]
    assert all(len(b) == i1 - i0 for b, i0, i1 in blocks)
    for name in kept.channels:   # the keyphasor too: a pulse on a block's first sample is neither lost nor doubled
        assert np.array_equal(np.concatenate([b[name] for b, _, _ in blocks]), kept[name]), name
    assert np.array_equal(np.concatenate([b.t for b, _, _ in blocks]), kept.t)
    pulses = np.nonzero(kept["keyphasor"])[0]
    assert all(np.min(np.abs(pulses - i0)) <= 1 for _, i0, _ in blocks[1:])


def test_a_streamed_run_holds_a_few_blocks_whatever_its_length(machine):
    sim = Simulation(machine, [], QUIET)
    widths = []
    for duration in (1.0, 4.0):
        sim.run(SpeedProfile.constant(machine, 2000.0, duration, settle=0.0),
                on_block=lambda block, i0, i1: widths.append(sim.kernel.record.shape[1]), keep=False)
    assert len(set(widths)) == 1 and widths[0] < 3 * 1250


def test_a_streamed_run_that_stops_sends_its_last_block(machine):
    m = machine.with_effects({"unbalance": {"scale": 10.0}})
    with pytest.raises(SimulationError) as kept_stop:
        simulate(m, [], rpm=2000, duration=0.5, settle=0.0, options=QUIET)
    kept = kept_stop.value.result
    blocks = []
    with pytest.raises(SimulationError) as e:
        simulate(m, [], rpm=2000, duration=0.5, settle=0.0, options=QUIET,
                 on_block=lambda block, i0, i1: blocks.append(block), keep=False)
    assert e.value.result.events and len(e.value.result) == 0
    assert np.array_equal(np.concatenate([b["x1"] for b in blocks]), kept["x1"])
