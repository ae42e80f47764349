"""The pose-based end phase, in parts that are each testable alone (``phase`` composes them;
``core.switching`` runs it beside Table 1's laws):

- ``observer``: the base pose from H, predicted between frames, corrected by each H;
- ``focal``: the online focal-length estimate;
- ``plane``: the plane distance in use, learnt from the commanded motion;
- ``posture``: Aicardi's posture law and the re-approach via a point behind the goal;
- ``verdict``: the tolerances (one "outside" predicate for the verdict and the re-approach);
- ``evidence``: which frames' H are eq. 9's (a plane facing the target camera).
"""
from .focal import FocalLengthEstimate
from .observer import PoseObserver
from .phase import PoseEndPhase
from .plane import PlaneScale
from .posture import PostureLaw
from .verdict import PoseVerdict

__all__ = ['FocalLengthEstimate', 'PlaneScale', 'PoseEndPhase', 'PoseObserver', 'PostureLaw',
           'PoseVerdict']
