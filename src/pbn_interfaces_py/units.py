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


def through_metres(p_mm) -> tuple[float, ...]:
    """A position in mm as it comes back from a message in metres: exactly what a node reads of
    what another published (so that the in-process chain sees the nodes' doubles)."""
    return tuple((v / MM_PER_M) * MM_PER_M for v in p_mm)
