"""The missions shipped inside the package, found with :mod:`importlib.resources` so that an
installed wheel (not only a checkout) has them, and the ``uav-soil missions`` command."""

from __future__ import annotations

import argparse
import shutil
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from uav_soil.errors import ConfigError

__all__ = ["ShippedMission", "find_shipped", "mission_dir", "register", "resolve_mission",
           "shipped_missions"]

_PACKAGE = "uav_soil.missions"


@dataclass(frozen=True)
class ShippedMission:
    """One mission file of the package."""

    name: str
    """The file's stem, which ``--mission`` accepts in place of a path."""
    path: Path
    """Where the installed file is."""
    description: str
    """``[mission] description`` of the file ('' if it has none or does not parse)."""


def mission_dir() -> Path:
    """The installed ``uav_soil/missions`` folder on the file system."""
    root = resources.files(_PACKAGE)
    if not isinstance(root, Path):  # a zip import: no real files to hand to the loader
        raise ConfigError(f"the shipped missions are not on the file system ({root}); "
                          "install uav-soil unzipped")
    return root


def shipped_missions() -> list[ShippedMission]:
    """Every shipped mission: the ``*.toml`` files of the folder itself (sub-folders hold
    the data that missions refer to), sorted by name."""
    out = []
    for p in sorted(mission_dir().glob("*.toml")):
        try:
            desc = str(tomllib.loads(p.read_text("utf-8")).get("mission", {})
                       .get("description", ""))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, AttributeError):
            desc = ""
        out.append(ShippedMission(name=p.stem, path=p, description=desc))
    return sorted(out, key=lambda m: m.name)


def find_shipped(name: str) -> ShippedMission | None:
    """The shipped mission called ``name``, ``name.toml`` or ``missions/name.toml``."""
    stem = Path(name).name.removesuffix(".toml")
    parent = Path(name).parent
    if name.endswith(".toml") and parent not in (Path("."), Path("missions")):
        return None
    return next((m for m in shipped_missions() if m.name == stem), None)


def resolve_mission(text: str) -> Path:
    """The file ``--mission text`` means: an existing path as given, else the shipped mission
    of that name (``paper-low-visibility``, ``missions/paper-low-visibility.toml``), else the
    path as given (whose loading then says it cannot be read)."""
    p = Path(text)
    if p.exists():
        return p
    hit = find_shipped(text)
    return hit.path if hit is not None else p


def register(sub: Any) -> None:
    p = sub.add_parser("missions", help="list the shipped mission files, or copy one out to edit",
                       description="List the mission files shipped with uav-soil; with "
                       "--copy NAME, copy one to a file you can edit and fly with --mission.")
    p.add_argument("--copy", metavar="NAME", default=None,
                   help="shipped mission to copy (its name, as listed)")
    p.add_argument("--to", type=Path, default=None, metavar="PATH",
                   help="where to copy it (default ./NAME.toml; a folder takes NAME.toml)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.copy is None:
        if args.to is not None or args.force:
            raise ConfigError("--to and --force go with --copy NAME")
        missions = shipped_missions()
        width = max((len(m.name) for m in missions), default=0)
        for m in missions:
            print(f"{m.name:<{width}}  {m.description}")
        print(f"\n{len(missions)} missions in {mission_dir()}; fly one with "
              "`uav-soil fly --mission NAME`, review a sampling one's plan with "
              "`uav-soil plan NAME`, copy one to edit with `uav-soil missions --copy NAME`.")
        return 0
    hit = find_shipped(args.copy)
    if hit is None:
        names = ", ".join(m.name for m in shipped_missions())
        raise ConfigError(f"no shipped mission {args.copy!r}; shipped: {names}")
    dest = args.to if args.to is not None else Path(f"{hit.name}.toml")
    if dest.is_dir():
        dest = dest / f"{hit.name}.toml"
    if dest.exists() and not args.force:
        raise ConfigError(f"{dest} exists; add --force to overwrite it")
    # the files the mission names, beside the copy where it will look for them
    extra = [(src, dest.parent / rel) for rel, src in mission_files(hit.path)]
    for src, to in extra:
        if to.exists() and not args.force and to.read_bytes() != src.read_bytes():
            raise ConfigError(f"{to} exists and differs from the shipped {src.name}; add "
                              "--force to overwrite it")
    try:
        shutil.copyfile(hit.path, dest)
        for src, to in extra:
            to.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, to)
    except OSError as exc:
        raise ConfigError(f"cannot write {dest}: {exc.strerror or exc}") from exc
    also = "".join(f", {to}" for _, to in extra)
    print(f"copied {hit.name} to {dest}{also}; edit it, then "
          f"`uav-soil fly --mission {dest}`")
    return 0


def mission_files(path: Path) -> list[tuple[Path, Path]]:
    """The files a mission refers to by a path relative to itself (``[area] boundary``,
    ``[sampling] zones``, ``[sim] map``; a Shapefile with its .shx, .dbf, .prj, .cpg), as
    (that relative path, the file), those that exist."""
    try:
        doc = tomllib.loads(path.read_text("utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return []
    out: list[tuple[Path, Path]] = []
    for sec, key in (("area", "boundary"), ("sampling", "zones"), ("sim", "map")):
        v = doc.get(sec, {}).get(key) if isinstance(doc.get(sec), dict) else None
        if not isinstance(v, str) or not v or Path(v).is_absolute() or ".." in Path(v).parts:
            continue
        rels = [Path(v)]
        if Path(v).suffix.lower() == ".shp":
            rels += [Path(v).with_suffix(s) for s in (".shx", ".dbf", ".prj", ".cpg")]
        out += [(r, path.parent / r) for r in rels if (path.parent / r).is_file()]
    return out
