"""How a run ended and what to try, as records: StopReason (kind, t, agent) rendered into
summary.json's reason, Advice with its numbers rendered into the warnings and the CLI's fix,
and the check command's graph row computed from the engine's graph."""

from __future__ import annotations

import numpy as np
import pytest

from chainsym.cli.derivation import _graph_row
from chainsym.cli.run import divergence_hint
from chainsym.runtime.graph import CSRGraph
from chainsym.runtime.outcome import Advice, StopKind, StopReason
from chainsym.runtime.preflight import stiffness_estimate, turn_rate_advice


@pytest.mark.parametrize("stop, text", [
    (StopReason(StopKind.COMPLETE, 20.0), None),
    (StopReason(StopKind.NONFINITE, 0.4, "r1"), "non-finite state at t = 0.4 s in agent r1"),
    (StopReason(StopKind.EVALUATION, 1.25, "leader"),
     "evaluation failure at t = 1.25 s in agent leader"),
    (StopReason(StopKind.SIGINT, 333.5), "interrupted by SIGINT at t = 333.5 s"),
    (StopReason(StopKind.SIGTERM, 734.0), "interrupted by SIGTERM at t = 734 s"),
])
def test_stop_reason_renders_the_reason_summary_json_holds(stop, text):
    assert stop.text == text
    assert stop.complete == (text is None)
    assert stop.kind.signal == ("interrupted" in (text or ""))


def test_advice_carries_its_numbers_and_renders_the_warning():
    one = CSRGraph(1, np.array([0, 0]), np.zeros(0, dtype=np.int64), np.zeros(0),
                   np.array([1.0]))
    st = stiffness_estimate(one, np.array([50.0, 50.0]), np.zeros(2), 1.0, 1e-4, 10.0, 0.05)
    assert not st.ok
    adv = st.advice()
    assert (adv.suggested_dt, adv.suggested_floor) == (st.suggested_dt, st.suggested_floor)
    assert adv.text.startswith(f"stiffness: dt * rate = {st.dt_rate:.2f}")
    assert f"try --dt {st.suggested_dt:.6g}" in adv.text
    turn = turn_rate_advice(100.0, 0.01)
    assert turn.suggested_dt == pytest.approx(0.002) and "1 rad per step" in turn.text
    assert turn_rate_advice(1.0, 0.01) is None


def test_divergence_hint_uses_the_advice_numbers_not_its_text():
    advice = [Advice("stiffness", 3.0, 600.0, 0.00333), Advice("turn rate", 0.8, 80.0, 0.0025)]
    assert divergence_hint(advice, "kinematic", 0.005).startswith(
        "try --dt 0.0025 (the stiffness estimate) or a larger controller.smoothing.floor")
    # a suggestion that shows as the current step is no suggestion
    assert divergence_hint([Advice("stiffness", 2.6, 260.0, 0.0099999999)], "kinematic",
                           0.01).startswith("try a smaller --dt (e.g. 0.0025)")
    assert "B~ and M~" in divergence_hint([], "adaptive", 0.01)


def test_graph_row_reports_agents_the_leader_does_not_reach():
    class Team:
        names = ("a", "b", "c")

    class Spec:
        m = 3
        agents = Team()
    # the leader pins a; b hears a; c hears nobody
    g = CSRGraph(3, np.array([0, 0, 1, 1]), np.array([0]), np.array([1.0]),
                 np.array([1.0, 0.0, 0.0]))
    assert list(g.reachable()) == [True, True, False]
    ok, figure = _graph_row(Spec, g)
    assert not ok and figure.startswith("2 of 3 agents reached") and "not reached: c" in figure
    chain = CSRGraph(3, np.array([0, 0, 1, 2]), np.array([0, 1]), np.ones(2),
                     np.array([1.0, 0.0, 0.0]))
    assert _graph_row(Spec, chain) == (True, "3 of 3 agents reached, 2 directed links, "
                                             "1 hear the leader")
