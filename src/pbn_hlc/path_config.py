"""`PathConfig`: the reference path's section of a run config, and `make_path`, which builds the
path it names (checked against the needle's Kmax)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec

from .path import ReferencePath, from_points, helix_path, paper_path, read_points_csv, straight_path


@dataclass(frozen=True)
class PathConfig:
    """Reference path. kind: paper | straight | helix | csv."""

    kind: str = field(default="paper", metadata=spec(choices=("paper", "straight", "helix", "csv")))
    length: float = field(default=120.0, metadata=spec(0.0, 10000.0, lo_open=True, unit="mm"))
    curvature: float = field(default=0.01, metadata=spec(0.0, 1.0, unit="1/mm", doc="helix"))
    torsion: float = field(default=0.01, metadata=spec(-1.0, 1.0, unit="1/mm", doc="helix"))
    file: str = field(default="", metadata=spec(doc="csv: x, y, z in mm, relative to the config file"))
    smoothing: float = field(default=0.05, metadata=spec(0.0, None, unit="mm^2", doc="csv"))
    ds: float = field(default=0.1, metadata=spec(0.001, 10.0, unit="mm", doc="table step"))


def make_path(pc: PathConfig, kmax: float, base_dir: str = ".") -> ReferencePath:
    """A reference path from its config section (csv files relative to base_dir), checked against Kmax."""
    if pc.kind == "paper":
        path = paper_path(pc.length, ds=pc.ds)
    elif pc.kind == "straight":
        path = straight_path(pc.length, ds=pc.ds)
    elif pc.kind == "helix":
        path = helix_path(pc.curvature, pc.torsion, pc.length, ds=pc.ds)
    else:
        if not pc.file:
            raise ConfigError("path.file", pc.file, "a CSV file of x, y, z points (mm) when path.kind is csv")
        f = Path(pc.file) if Path(pc.file).is_absolute() else Path(base_dir) / pc.file
        if not f.is_file():
            raise ConfigError("path.file", pc.file, f"an existing CSV file (looked for {f})")
        path = from_points(read_points_csv(f), smoothing=pc.smoothing, ds=pc.ds, name=f.stem)
    path.check_curvature(kmax)
    return path
