"""The modal bake's pacing keeps Blender's own work (redraws) to a small share of the time,
and changes nothing where that work is cheap. Simulated clock: no Blender needed."""

import pytest

from radiosity_addon.blender.pacing import MAX_BUDGET, Pacing

INTERVAL, BUDGET, PREVIEW = 0.1, 0.08, 0.25


def simulate(status_redraw, preview_redraw, write=0.01, seconds=30.0):
    """Ticks as Blender runs them: the solver works for the budget, a preview is written
    when due, then Blender redraws (the status bar every tick, the viewport after a
    preview) and the timer fires again. Returns (solver time, Blender's own time,
    previews, budgets used)."""
    pace = Pacing(INTERVAL, BUDGET, PREVIEW)
    t = 0.0
    solver = own = 0.0
    previews = 0
    budgets = []
    while t < seconds:
        pace.begin(t)
        b = pace.budget
        budgets.append(b)
        t += b
        solver += b
        wrote = pace.preview_due(t)
        if wrote:
            t += write
            own += write
            pace.previewed(t, write)
            previews += 1
        pace.end(t)
        redraw = status_redraw + (preview_redraw if wrote else 0.0)
        t += redraw + max(0.0, INTERVAL - b)  # then the timer's next tick
        own += redraw
    return solver, own, previews, budgets


def test_with_a_fast_display_nothing_changes():
    """GPU-like redraws (2 ms, 5 ms with a new preview): base slices, a preview every
    quarter second."""
    solver, own, previews, budgets = simulate(0.002, 0.003, write=0.002)
    assert max(budgets) == pytest.approx(BUDGET)
    assert previews == pytest.approx(30.0 / (PREVIEW + INTERVAL), rel=0.35)
    assert own / (solver + own) < 0.1


@pytest.mark.parametrize("status, preview", [(0.06, 0.25), (0.05, 0.5), (0.01, 0.8), (0.03, 1.5)])
def test_slow_redraws_take_a_quarter_of_the_time_at_most(status, preview):
    """Software OpenGL (measured: status bar 60 ms, viewport with the preview 0.25 s)
    and slower: Blender's share stays near 2 / (2 + 7) (with the fixed slices and preview
    spacing before, 0.06 / 0.25 s gave it 80 %), and previews keep coming."""
    solver, own, previews, budgets = simulate(status, preview)
    assert own / (solver + own) < 0.3
    assert previews >= 3  # over 30 s: one at least every 10 s or so
    assert max(budgets) <= MAX_BUDGET


def test_the_pacing_never_starves_blender_beyond_the_longest_slice():
    """Even where a status redraw costs more than a slice could cover, a slice stays at
    most MAX_BUDGET, so Esc and the viewport still react."""
    _solver, _own, _previews, budgets = simulate(1.0, 2.0)
    assert max(budgets) == MAX_BUDGET
