"""Stage timing hooks: the places where the pipeline says how long each stage took.

A hook is a callable ``hook(stage, ms)``. The matcher, the estimator and the pipeline call
their hooks after each stage they own (names in :data:`STAGES`), so a benchmark measures
the code as it runs instead of patching it. With no hooks a stage costs one call more.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Mapping, Sequence

Hook = Callable[[str, float], None]

# stage -> the stage that contains it ('' for the pipeline's own, outermost stages)
STAGES = {
    'match': '', 'wire': '', 'estimate': '', 'control': '',
    'image_conversion': 'match',   # FeatureMatcher: the grey conversion
    'detect_describe': 'match',    # FeatureMatcher: keypoints and descriptors
    'track': 'match',              # FeatureMatcher: optical flow of the last frame's matches
    'F': 'estimate', 'H': 'estimate',  # TwoViewEstimator: the robust fits alone
}


def own_times(ms: Mapping[str, float]) -> dict[str, float]:
    """Each stage of :data:`STAGES` without the stages inside it, from summed wall times
    ``ms`` (ms, by stage; a stage not timed counts 0)."""
    return {s: ms.get(s, 0.0) - sum(ms.get(i, 0.0) for i, outer in STAGES.items() if outer == s)
            for s in STAGES}


def timed(hooks: Sequence[Hook], stage: str, fn: Callable[..., Any], *args: Any,
          **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, its wall time (ms) told to each hook as ``stage``."""
    if not hooks:
        return fn(*args, **kwargs)
    t0 = time.perf_counter()
    try:
        return fn(*args, **kwargs)
    finally:
        ms = (time.perf_counter() - t0) * 1e3
        for h in hooks:
            h(stage, ms)
