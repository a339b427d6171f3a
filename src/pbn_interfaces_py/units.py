"""Unit conversions. Config and cores use the paper's units (mm, s, rad, 1/mm);
ROS topics use SI (REP 103). Convert only at the boundary, with these."""

MM_PER_M = 1000.0


def mm_to_m(x: float) -> float:
    """Length in mm -> m."""
    return x / MM_PER_M


def m_to_mm(x: float) -> float:
    """Length in m -> mm."""
    return x * MM_PER_M


def per_mm_to_per_m(k: float) -> float:
    """Curvature in 1/mm -> 1/m."""
    return k * MM_PER_M
