"""The figures of `beips sim --plot` are readable: a title, units on every axis, the phases named, no
offset tick labels, and limits a single spike does not flatten."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from rt.offline import plots  # noqa: E402
from rt.offline.runner import OfflineSim  # noqa: E402


pytestmark = pytest.mark.slow             # a whole-profile run shared by every test


@pytest.fixture(scope="module")
def run(short_profile):
    # the short profile's second segment holds manoeuvring and the berth rapid charge
    res = OfflineSim(str(short_profile), record_every_s=1.0).run(progress=False)
    return res.series, res.summary


@pytest.mark.parametrize("name,make", plots.FIGURES)
def test_every_figure_has_a_title_units_and_plain_ticks(run, name, make):
    fig = make(*run)
    try:
        axes = fig.get_axes()
        assert any(a.get_title() for a in axes), name
        for a in axes:
            assert "[" in a.get_ylabel() or a.get_ylabel() == "converters active", (name, a.get_ylabel())
            assert not a.yaxis.get_major_formatter().get_useOffset(), (name, a.get_ylabel())
    finally:
        plots.plt.close(fig)


def test_power_flow_names_every_flow_and_the_phases(run):
    series, summary = run
    fig = plots.power_flow_figure(series, summary)
    try:
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert {"battery (+ discharge)", "shore charger", "drives (DC)", "hotel", "losses"} <= set(labels)
        assert {"transit", "manoeuvring", "berth"} <= set(labels)
        # the flows balance: battery + shore = drives + hotel + losses, by construction of 'losses'; the
        # losses are a small share of what the sources give (converters, cables, the DC/AC converter)
        lines = {ln.get_label(): np.asarray(ln.get_ydata()) for ln in fig.axes[0].get_lines()}
        src = lines["battery (+ discharge)"] + lines["shore charger"]
        assert np.sum(np.abs(lines["losses"])) < 0.2 * np.sum(np.abs(src))
    finally:
        plots.plt.close(fig)


def test_the_charge_spike_does_not_flatten_the_bus_and_current_axes(run):
    series, summary = run
    fig = plots.ship_battery_bus_figure(series, summary)
    try:
        cur = next(a for a in fig.axes if a.get_ylabel().startswith("battery current"))
        bus = next(a for a in fig.axes if a.get_ylabel().startswith("DC bus"))
        i = np.asarray(series["i_batt"])
        lo, hi = cur.get_ylim()
        assert hi - lo < 1.5 * (np.percentile(i, 99.5) - np.percentile(i, 0.5)) + 200
        blo, bhi = bus.get_ylim()
        assert bhi - blo >= 20.0                          # a flat 750 V bus is shown +-10 V, not +-0.001 V
    finally:
        plots.plt.close(fig)
