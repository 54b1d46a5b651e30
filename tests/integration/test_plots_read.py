"""Plots a person reads: axes named from the spec, true parameter values with the
estimates, input limits and a zoom past the start-up spike, a note when decimated."""

from __future__ import annotations

import numpy as np

from chainsym.report.plots import PlotContext, make_figures, plot_context
from conftest import names, synthetic


def _adaptive_data(N: int = 200):
    data = synthetic(3, 3, "A", "adaptive", N=N)
    data["tau"][:3] = 5000.0                       # the start-up spike
    data["beta"] = np.cumsum(np.full((N, 3, 1), 2.6), axis=0)   # 2.6 rad per record
    return data


def test_axes_named_from_the_spec_and_decimation_said():
    ctx = PlotContext(configuration=("X", "Y", "theta"), units={"X": "m", "Y": "m"},
                      record_every=20)
    figs = make_figures(_adaptive_data(), ("m", "I"), names(3), "adaptive", "A", ctx)
    ax = figs["paths.png"].axes[0]
    assert ax.get_xlabel() == "$X$ [m]" and ax.get_ylabel() == "$Y$ [m]"      # mathtext
    assert "decimated (one sample every 20 steps)" in ax.get_title()
    plain = make_figures(_adaptive_data(), ("m", "I"), names(3), "adaptive", "A")
    assert plain["paths.png"].axes[0].get_xlabel() == "$q_{1}$"  # no context: generic


def test_estimates_with_true_values_and_inputs_zoomed_with_limits():
    true = np.array([[10.0, 5.0], [11.0, 5.5], [9.0, 4.5]])
    ctx = PlotContext(true_parameters=true, input_limits={0: (-8.0, 8.0)})
    figs = make_figures(_adaptive_data(), ("m", "I"), names(3), "adaptive", "A", ctx)
    pax = figs["parameters.png"].axes[0]
    levels = sorted({round(float(ln.get_ydata()[0]), 6) for ln in pax.get_lines()
                     if ln.get_linestyle() == ":"})
    assert levels == [9.0, 10.0, 11.0]
    iax = figs["inputs.png"].axes
    lo, hi = iax[0].get_ylim()
    assert hi < 100 and lo > -100                  # the 5000 spike is off the scale
    assert "start-up peaks" in iax[0].get_title() and "input limits" in iax[0].get_title()
    assert any(ln.get_linestyle() == "--" and ln.get_color() == "red"
               and ln.get_ydata()[0] == 8.0 for ln in iax[0].get_lines())


def test_plot_context_of_the_paper_spec(paper_spec):
    ctx = plot_context(paper_spec, "adaptive")
    assert ctx.configuration == ("X", "Y", "theta") and ctx.position == (0, 1)
    assert ctx.true_parameters.shape == (5, 2) and ctx.true_parameters[1, 0] == 11.0
    assert ctx.record_every == 20
