"""Takes made from takes, for the benchmarks: the same dance played at another speed."""

from __future__ import annotations

import pyengine


def time_warped(m: pyengine.Motion, factor: float) -> pyengine.Motion:
    """``m`` played ``factor`` times as long at its own frame rate (resampled, relabelled):
    its frames are new poses between the original ones, not copies of them."""
    frames = max(2, round((m.num_frames - 1) * factor) + 1)
    dense = m.resampled(m.duration / (frames - 1))
    text = pyengine.dumps_bvh(dense)
    head, _, rest = text.partition("Frame Time:")
    _, _, values = rest.partition("\n")
    return pyengine.loads_bvh(f"{head}Frame Time: {m.frame_time!r}\n{values}", "warped")
