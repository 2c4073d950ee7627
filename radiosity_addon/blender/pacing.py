"""How the interactive bake shares Blender's main thread with Blender itself (no bpy).

Each timer tick runs the solver for a slice, then Blender redraws what changed: the
status bar every tick, the viewport after each preview. With a GPU that costs a few
milliseconds; with software OpenGL (virtual machines, remote desktops) a redraw of the
viewport showing the preview took 0.25 s and the status bar 60 ms, which made the Cornell
box's bake 2.6x slower with the live preview than without. So the time Blender spends
between two ticks is measured, and the slices and the previews are spaced out to keep it
to about a quarter of the bake's time (an eighth for the status bar, an eighth for the
previews).
"""

from __future__ import annotations

SHARE = 7.0  # the solver gets this many times what each kind of Blender's work costs
MAX_BUDGET = 0.5  # longest slice: Esc and the viewport react within about this
SMOOTHING = 0.5  # weight of the newest measurement in the running estimates


class Pacing:
    """Slice length and preview spacing for a modal bake whose timer fires every
    ``interval`` seconds (times from ``time.perf_counter``)."""

    def __init__(self, interval: float, budget: float, preview_interval: float) -> None:
        self.interval = interval
        self.base_budget = budget
        self.preview_interval = preview_interval
        self.plain = 0.0  # Blender's own time between two ticks with no new preview
        self.after_preview = 0.0  # the same after a tick that wrote a preview
        self.write = 0.0  # time to write one preview into the meshes
        self._began: float | None = None
        self._ended: float | None = None
        self._previewed = False
        self._next_preview: float | None = None
        self._preview_at = 0.0

    def begin(self, now: float) -> None:
        """A tick starts: what Blender did since the last one ended is its own cost
        (less the wait for the timer, when the last slice was shorter than the
        interval)."""
        if self._began is not None and self._ended is not None:
            idle = max(0.0, self.interval - (self._ended - self._began))
            own = max(0.0, now - self._ended - idle)
            if self._previewed:
                self.after_preview = _mix(self.after_preview, own)
                self._space_preview()  # now that its redraw is known too
            else:
                self.plain = _mix(self.plain, own)
        self._began = now
        self._previewed = False

    @property
    def budget(self) -> float:
        """Seconds of solver work for this tick."""
        return min(MAX_BUDGET, max(self.base_budget, SHARE * self.plain))

    def preview_due(self, now: float) -> bool:
        if self._next_preview is None:
            self._next_preview = now + self.preview_interval
        return now >= self._next_preview

    def previewed(self, now: float, write_seconds: float) -> None:
        """A preview was written (taking ``write_seconds``): the next one waits until
        it and its redraw are a small share of the time."""
        self.write = _mix(self.write, write_seconds)
        self._previewed = True
        self._preview_at = now
        self._space_preview()

    def _space_preview(self) -> None:
        cost = self.write + max(0.0, self.after_preview - self.plain)
        self._next_preview = self._preview_at + max(self.preview_interval, SHARE * cost)

    def end(self, now: float) -> None:
        self._ended = now


def _mix(old: float, new: float) -> float:
    return new if old == 0.0 else (1.0 - SMOOTHING) * old + SMOOTHING * new
