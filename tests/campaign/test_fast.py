"""The campaign's vectorized fast path against the reference (the pure core and sim_bridge's plant, one run
at a time): the same rows to within float tolerance on random designs and scenarios, noise, delay and
every variant, including runs that diverge."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from offboard.campaign.config import RunSpec
from offboard.campaign.run import compute_batch, compute_run


def close(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-7, abs_tol=1e-9)
    return bool(a == b)


def same_rows(fast: dict[str, Any], ref: dict[str, Any]) -> None:
    for k, expected in ref.items():
        if k not in ("wall_s", "worker"):
            assert close(fast[k], expected), (k, fast[k], expected)


run = st.fixed_dictionaries({
    "knowledge": st.floats(0.5, 1.4),
    "knowledge_inertia": st.floats(0.7, 1.3),
    "disturbance_scale": st.floats(-1.5, 1.5),
    "initial_deg": st.floats(-40.0, 40.0),
    "noise_att_deg": st.sampled_from([0.0, 0.1]),
    "noise_rate_deg_s": st.sampled_from([0.0, 2.0]),
    "delay_ms": st.sampled_from([0.0, 10.0, 30.0]),
})


@pytest.mark.long
@pytest.mark.offline
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params=st.sampled_from(["flyable", "paper"]), ts=st.sampled_from([0.002, 0.005, 0.01]),
       runs=st.lists(run, min_size=1, max_size=5), seed=st.integers(1, 10_000))
def test_the_fast_path_gives_the_reference_rows(params: str, ts: float, runs: list[dict[str, float]],
                                                seed: int) -> None:
    specs = [RunSpec(i, params, (("ts", ts), *r.items()), seed + i, 2.0, ("ndo", "no_ndo", "full_info"), 0.5,
                     5.0) for i, r in enumerate(runs)]
    fast = compute_batch(specs)
    for spec, row in zip(specs, fast, strict=True):
        same_rows(row, compute_run(spec))


def test_diverging_runs_diverge_at_the_same_sample() -> None:
    """The paper's 1 ms design carried to 10 ms with 40 % knowledge: it leaves ±90° (reference and fast alike)."""
    specs = [RunSpec(i, "paper", (("ts", 0.01), ("knowledge", k)), 1, 3.0, ("ndo", "no_ndo"), 0.0, None)
             for i, k in enumerate([0.4, 1.0])]
    fast = compute_batch(specs)
    refs = [compute_run(s) for s in specs]
    for f, r in zip(fast, refs, strict=True):
        same_rows(f, r)
    assert refs[0]["ndo_diverged"] and refs[0]["ndo_diverged_at_s"] is not None  # the case is a divergence


def test_a_knowledge_group_scales_only_its_parameters() -> None:
    from offboard.control.params import load_param_set
    from offboard.experiments.scenario import Scenario

    v = load_param_set("flyable").vehicle
    b = Scenario(ts_s=0.01, knowledge_factor=0.8, knowledge_groups=(("inertia", 1.25),)).believed(v)
    assert b.ix_kg_m2 == v.ix_kg_m2 * 0.8 * 1.25 and b.iz_kg_m2 == v.iz_kg_m2 * 0.8 * 1.25
    assert b.l_m == v.l_m * 0.8 and b.jr_kg_m2 == v.jr_kg_m2 * 0.8
