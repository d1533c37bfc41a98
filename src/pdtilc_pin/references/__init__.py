"""Reference trajectories: the contract, a registry of types, limit checks.

Types (``[reference] type`` in a config): ``sinusoid``, ``waypoints``, ``csv``,
``min_jerk``; ``sampled`` stores a user's reference by its samples in run metadata.
Adding a type is one module with one class and :func:`register_reference`
(see docs/adding-a-reference.md).
"""

from .base import (
    REFERENCES,
    Reference,
    describe_reference,
    reference_class,
    reference_config_keys,
    reference_config_types,
    reference_from_dict,
    register_reference,
    sample_reference,
)

# isort: off
# Registration order is the order `pdtilc` lists the types in.
from .sinusoid import SinusoidReference
from .waypoints import WaypointReference
from .csv_file import CsvReference, read_trajectory_csv
from .limits import LimitMargins, check_reference_limits
from .min_jerk import MinJerkReference
from .sampled import SampledReference
# isort: on

__all__ = [
    "REFERENCES",
    "CsvReference",
    "LimitMargins",
    "MinJerkReference",
    "Reference",
    "SampledReference",
    "SinusoidReference",
    "WaypointReference",
    "check_reference_limits",
    "describe_reference",
    "read_trajectory_csv",
    "reference_class",
    "reference_config_keys",
    "reference_config_types",
    "reference_from_dict",
    "register_reference",
    "sample_reference",
]
