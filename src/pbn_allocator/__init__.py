"""Segment allocator: the QP of eqs. (8)-(9) under offset and rate bounds."""

from .allocator import AllocationProblem, AllocationSolution, SegmentAllocator
from .config import AllocatorConfig

__all__ = ["AllocationProblem", "AllocationSolution", "SegmentAllocator", "AllocatorConfig"]
