"""The base station: reference planner, controllers, beamforming optimiser and station loop."""

from gcs_bs.errors import GcsError

__all__ = ["GcsError"]
