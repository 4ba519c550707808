"""The progress bar of a run (tqdm), named for what it counts."""

from __future__ import annotations

import contextlib

#: What the progress bar counts, by the column a sweep varies ("": the frames of a sequence).
_UNITS = {"": "frame", "angle": "angle", "view": "view", "n": "light count", "material": "material"}


class NoBar:
    """The progress bar of a run that shows none."""

    def update(self, _=1):
        pass

    def set_postfix_str(self, _):
        pass

    def close(self):
        pass


def progress_bar(total: int, done: int, enabled: bool, x_column: str = ""):
    """A bar over ``total`` units, ``done`` of them already; a :class:`NoBar` unless ``enabled``."""
    if not enabled:
        return NoBar()
    from tqdm import tqdm

    unit = _UNITS.get(x_column, "unit")
    return tqdm(total=total, initial=done, unit=" " + unit, desc=unit + "s", dynamic_ncols=True)


def phase_bar(total: int, desc: str, enabled: bool, unit: str = "step"):
    """A bar over the ``total`` steps of a phase of a run that is not its units (the GTs at half
    resolution, the report), removed when done; a :class:`NoBar` unless ``enabled``."""
    if not enabled:
        return NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit=" " + unit, desc=desc, dynamic_ncols=True, leave=False)


#: Whether work inside a unit (the first exact GT of a view) shows bars of its own: set while an
#: in-process run with a progress bar runs (a Dask worker, another process, never sees it).
_INNER = False


@contextlib.contextmanager
def inner_bars(enabled: bool):
    """While the block runs, :func:`gt_progress` gives a callback when ``enabled``."""
    global _INNER
    before, _INNER = _INNER, bool(enabled)
    try:
        yield
    finally:
        _INNER = before


def gt_progress(desc: str = "first exact GT of the view", enabled: bool | None = None):
    """None, or a ``(done, total, rays)`` callback for :func:`renderers.ground_truth` (``progress=``)
    that draws a bar of the scene pixels whose shadow rays are cast, with the rays so far
    (``enabled`` None: inside :func:`inner_bars` only)."""
    if not (_INNER if enabled is None else enabled):
        return None
    state = {}

    def report(done: int, total: int, rays: int) -> None:
        bar = state.get("bar")
        if bar is None:
            from tqdm import tqdm

            bar = state["bar"] = tqdm(total=total, desc=desc, unit=" px", dynamic_ncols=True, leave=False)
        bar.update(done - bar.n)
        bar.set_postfix_str(f"{rays / 1e6:.1f} M rays cast", refresh=True)
        if done >= total:  # the next GT that casts rays starts a bar of its own
            bar.close()
            state.clear()

    return report
