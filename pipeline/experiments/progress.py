"""The progress bar of a run (tqdm), named for what it counts."""

from __future__ import annotations

#: What the progress bar counts, by the column a sweep varies ("": the frames of a sequence).
_UNITS = {"": "frame", "angle": "angle", "view": "view", "n": "light count", "material": "material"}


class NoBar:
    """The progress bar of a run that shows none."""

    def update(self, _):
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
