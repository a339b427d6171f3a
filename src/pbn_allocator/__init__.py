"""Segment allocator: the QP of eqs. (8)-(9) under offset and rate bounds."""

from .allocator import AllocationProblem, AllocationSolution, SegmentAllocator, closest_reachable, is_limited
from .config import AllocatorConfig

__all__ = ["closest_reachable", "is_limited", "AllocationProblem", "AllocationSolution", "SegmentAllocator", "AllocatorConfig"]
