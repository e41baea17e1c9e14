"""Scale-out on Ray: the runtime (start or join a cluster, sized and checked), an ordered map over actors
(evaluation trials, comparison jobs) and, on top, the actor–learner trainer.

Ray is optional (``pip install -e '.[ray]'``): nothing here imports it until a parallel job starts, and
the serial paths never import this package's Ray-using parts.
"""

from pushgrasp.distributed.runtime import RayNotInstalledError, RayOptions, ray_session

__all__ = ["RayNotInstalledError", "RayOptions", "ray_session"]
