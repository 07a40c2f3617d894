"""Road networks: recipes kept as data (``networks/*.toml``, shipped in the wheel as package data through
the link ``pctp_sumo/networks``), built with SUMO's own
tools, cached.

A recipe names a ``kind``: ``grid``/``spider``/``rand`` go through ``netgenerate``; ``roundabout`` and
``highway`` are written as plain nodes/edges XML and go through ``netconvert`` (``--roundabouts.guess``,
``--ramps.guess``); ``file`` takes a user's ``.net.xml`` as is or an ``.osm`` through ``netconvert``;
``sumo_example`` and ``resco`` name a network shipped by an installed package (``sim.packaged``). A
gzipped ``.net.xml.gz`` is unpacked once into the cache, so every later stage reads plain XML.
The built ``.net.xml`` is cached under ``$PCTP_SUMO_CACHE`` (default ``~/.cache/pctp-sumo``) by a content
hash of (recipe, SUMO version, input file bytes), written to a temporary name and renamed, so two
workers building the same network never see each other's half-written file.
"""

from __future__ import annotations

import gzip
import hashlib
import math
import os
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import orjson

from pctp_sumo.config import load_dataclass, read_toml, to_dict
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import atomic_write, cache_dir
from pctp_sumo.sim.packaged import NET_SUFFIXES, PACKAGED_KINDS, packaged_network, shipped_routes
from pctp_sumo.sim.toolchain import sumo_home, sumo_version

NETWORKS_DIR = Path(__file__).resolve().parents[1] / "networks"  # a link in a checkout, files in a wheel


@dataclass(frozen=True)
class NetworkRecipe:
    """How to build one road network. Lengths in metres, speeds in m/s.

    Kind-specific fields are ignored by other kinds: ``grid_*`` (grid), ``spider_*`` (spider),
    ``rand_*`` (rand), ``arms``/``ring_radius``/``arm_length`` (roundabout), ``highway_*`` (highway),
    ``path`` (file: a ``.net.xml``, ``.net.xml.gz`` or ``.osm``, relative to the recipe file;
    sumo_example: a file under the SUMO wheel's ``tools/game/``; resco: a RESCO folder of sumo-rl).
    ``netconvert``: extra options with which a given ``.net.xml`` is rebuilt through netconvert into
    the cache (e.g. ``--geometry.remove`` to merge pieces of one road, ``--remove-edges.by-type`` to
    drop service roads), so that a network finer than AV2's maps has AV2's lane segments per scene;
    empty: the file is used as it is. Not for a network whose shipped routes name its edges.
    ``source``: where a real network (and its demand) comes from and under which licence, quoted in
    datasheets; it does not change the network.
    """

    name: str
    kind: Literal["grid", "spider", "rand", "roundabout", "highway", "file", "sumo_example", "resco"]
    seed: int = 1
    lanes: int = 2
    speed: float = 13.89
    traffic_lights: bool = True
    sidewalks: bool = False
    crossings: bool = False
    bikelanes: bool = False
    grid_number: int = 5
    grid_length: float = 120.0
    spider_arms: int = 6
    spider_circles: int = 4
    spider_radius: float = 90.0
    rand_iterations: int = 60
    rand_min_distance: float = 80.0
    rand_max_distance: float = 180.0
    arms: int = 4
    ring_radius: float = 35.0
    arm_length: float = 220.0
    highway_length: float = 2400.0
    highway_ramps: int = 2
    highway_speed: float = 30.0
    path: str = ""
    netconvert: list[str] = field(default_factory=list)
    source: str = ""

    def __post_init__(self) -> None:
        if not self.name or "_" in self.name or "/" in self.name:
            raise ValueError(f"network name {self.name!r} must be non-empty, without '_' or '/'")
        if self.lanes < 1 or self.grid_number < 2 or self.spider_arms < 3 or self.arms < 3:
            raise ValueError(f"network {self.name!r}: lanes >= 1, grid_number >= 2, arms >= 3 required")
        if self.kind in ("file", *PACKAGED_KINDS) and not self.path:
            raise ValueError(f"network {self.name!r}: kind {self.kind!r} needs a path")
        if self.netconvert and self.kind == "resco":
            raise ValueError(f"network {self.name!r}: netconvert options would break its shipped routes")


def load_network_recipe(path: str | Path) -> NetworkRecipe:
    """Read ``networks/NAME.toml``; a relative ``path`` inside it is resolved against the file."""
    path = Path(path)
    recipe = load_dataclass(NetworkRecipe, read_toml(path), str(path))
    if recipe.kind == "file" and recipe.path and not Path(recipe.path).is_absolute():
        recipe = NetworkRecipe(**{**to_dict(recipe), "path": str((path.parent / recipe.path).resolve())})
    return recipe


def resolve_network(ref: str, base: Path | None = None) -> NetworkRecipe:
    """A network named in a dataset recipe: a bare name (``networks/NAME.toml``), a ``.toml`` path, or a
    user's ``.net.xml`` / ``.net.xml.gz`` / ``.osm`` file. A packaged network whose package or file is
    missing fails here, before anything is built."""
    recipe = _resolve(ref, base)
    if recipe.kind in PACKAGED_KINDS:
        packaged_network(recipe.kind, recipe.path, recipe.name)
    return recipe


def _resolve(ref: str, base: Path | None) -> NetworkRecipe:
    candidates = [Path(ref)] + ([base / ref] if base is not None else [])
    if ref.endswith((*NET_SUFFIXES, ".osm", ".osm.xml")):
        for c in candidates:
            if c.is_file():
                stem = c.name.split(".")[0].replace("_", "-") or "user"
                return NetworkRecipe(name=stem, kind="file", path=str(c.resolve()))
        raise PctpError(f"network file {ref!r} not found")
    if ref.endswith(".toml"):
        for c in candidates:
            if c.is_file():
                return load_network_recipe(c)
        raise PctpError(f"network recipe {ref!r} not found")
    named = NETWORKS_DIR / f"{ref}.toml"
    if named.is_file():
        return load_network_recipe(named)
    known = sorted(p.stem for p in NETWORKS_DIR.glob("*.toml"))
    raise PctpError(f"unknown network {ref!r}; known: {', '.join(known)} (or a .toml/.net.xml/.osm path)")


def source_file(recipe: NetworkRecipe) -> Path | None:
    """The input file a network is read from (a user's file or a packaged one), or None if it is
    generated."""
    if recipe.kind == "file":
        return Path(recipe.path)
    if recipe.kind in PACKAGED_KINDS:
        return packaged_network(recipe.kind, recipe.path, recipe.name)
    return None


def network_source(name: str) -> str:
    """A built-in network's ``source`` line (how a generated one is made); "" for a user's network."""
    path = NETWORKS_DIR / f"{name}.toml"
    if "/" in name or not path.is_file():
        return ""
    recipe = load_network_recipe(path)
    return (
        recipe.source or f"synthetic: built by SUMO's {_TOOL.get(recipe.kind, 'netconvert')} ({recipe.kind})"
    )


_TOOL = {"grid": "netgenerate", "spider": "netgenerate", "rand": "netgenerate"}


def recipe_hash(recipe: NetworkRecipe) -> str:
    fields = to_dict(recipe)
    del fields["source"]  # a note, not an input
    if not fields["netconvert"]:
        del fields["netconvert"]  # so networks without it keep the hash (and cache entry) they had
    h = hashlib.sha256(orjson.dumps(fields, option=orjson.OPT_SORT_KEYS))
    h.update(sumo_version().encode())
    # the input bytes (and a RESCO network's shipped routes, which its runs' demand is cut from)
    for src in (source_file(recipe), shipped_routes(recipe.kind, recipe.path, recipe.name)):
        if src is None:
            continue
        try:
            h.update(src.read_bytes())
        except OSError as e:
            raise PctpError(f"network {recipe.name!r}: cannot read {src}: {e.strerror}") from None
    return h.hexdigest()[:16]


def _gunzip(src: Path, out: Path) -> Path:
    try:
        data = gzip.decompress(src.read_bytes())
    except (OSError, EOFError, gzip.BadGzipFile) as e:
        raise PctpError(f"network file {src}: not a readable gzip file: {e}") from None
    atomic_write(out, data)
    return out


def build_network(recipe: NetworkRecipe) -> Path:
    """The recipe's ``.net.xml`` (built on first use, then served from the cache)."""
    src = source_file(recipe)
    if src is not None and src.name.endswith(NET_SUFFIXES):
        if not src.is_file():
            raise PctpError(f"network file {src} not found")
        if src.name.endswith(".net.xml") and not recipe.netconvert:
            return src
    out = cache_dir() / "networks" / f"{recipe.name}-{recipe_hash(recipe)}.net.xml"
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    if src is not None and src.name.endswith(".gz") and not recipe.netconvert:
        return _gunzip(src, out)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".build-") as tmp:
        tmp_net = Path(tmp) / "net.net.xml"
        _run_tool(_build_command(recipe, Path(tmp), tmp_net), recipe)
        if not tmp_net.is_file():
            raise PctpError(f"network {recipe.name!r}: SUMO wrote no network")
        os.replace(tmp_net, out)
    return out


def _common_options(recipe: NetworkRecipe) -> list[str]:
    opts = ["--seed", str(recipe.seed), "--no-turnarounds.except-deadend", "--no-warnings"]
    opts += ["--junctions.corner-detail", "5"]
    if recipe.sidewalks:
        opts += ["--sidewalks.guess"]
    if recipe.crossings:
        opts += ["--crossings.guess"]
    if recipe.bikelanes:
        opts += ["--bikelanes.guess"]
    if recipe.traffic_lights:
        # netgenerate: every junction signalised; netconvert (plain XML, OSM): SUMO's guess
        opts += ["-j", "traffic_light"] if recipe.kind in ("grid", "spider", "rand") else ["--tls.guess"]
    return opts


def _build_command(recipe: NetworkRecipe, tmp: Path, net: Path) -> list[str]:
    bin_dir = sumo_home() / "bin"
    lanes = ["-L", str(recipe.lanes), "-S", str(recipe.speed)]
    if recipe.kind == "grid":
        return [str(bin_dir / "netgenerate"), "--grid", "--grid.number", str(recipe.grid_number),
                "--grid.length", str(recipe.grid_length), "--grid.attach-length", str(recipe.grid_length),
                *lanes, *_common_options(recipe), "-o", str(net)]  # fmt: skip
    if recipe.kind == "spider":
        return [str(bin_dir / "netgenerate"), "--spider", "--spider.arm-number", str(recipe.spider_arms),
                "--spider.circle-number", str(recipe.spider_circles),
                "--spider.space-radius", str(recipe.spider_radius), "--spider.omit-center",
                *lanes, *_common_options(recipe), "-o", str(net)]  # fmt: skip
    if recipe.kind == "rand":
        return [str(bin_dir / "netgenerate"), "--rand", "--rand.iterations", str(recipe.rand_iterations),
                "--rand.min-distance", str(recipe.rand_min_distance),
                "--rand.max-distance", str(recipe.rand_max_distance), "--rand.connectivity", "0.9",
                "--random-lanenumber", *lanes, *_common_options(recipe), "-o", str(net)]  # fmt: skip
    if recipe.kind in ("roundabout", "highway"):
        nodes, edges = (_roundabout_xml if recipe.kind == "roundabout" else _highway_xml)(recipe)
        (tmp / "n.nod.xml").write_text(nodes)
        (tmp / "e.edg.xml").write_text(edges)
        extra = ["--roundabouts.guess"] if recipe.kind == "roundabout" else ["--ramps.guess"]
        return [str(bin_dir / "netconvert"), "-n", str(tmp / "n.nod.xml"), "-e", str(tmp / "e.edg.xml"),
                *extra, *_common_options(recipe), "-o", str(net)]  # fmt: skip
    if recipe.kind != "file" or recipe.path.endswith(NET_SUFFIXES):  # a given network, rebuilt
        src = source_file(recipe)
        return [str(bin_dir / "netconvert"), "-s", str(src), *recipe.netconvert, "--no-warnings",
                "-o", str(net)]  # fmt: skip
    # kind == "file", an OSM extract
    if not Path(recipe.path).is_file():
        raise PctpError(f"network file {recipe.path} not found")
    typemap = sumo_home() / "data" / "typemap" / "osmNetconvert.typ.xml"
    return [str(bin_dir / "netconvert"), "--osm-files", recipe.path, "--type-files", str(typemap),
            "--geometry.remove", "--ramps.guess", "--junctions.join", "--roundabouts.guess",
            *_common_options(recipe), *recipe.netconvert, "-o", str(net)]  # fmt: skip


def _run_tool(cmd: list[str], recipe: NetworkRecipe) -> None:
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise PctpError(f"network {recipe.name!r}: {Path(cmd[0]).name} failed to run: {e}") from None
    if res.returncode != 0:
        lines = [ln.strip() for ln in (res.stderr + res.stdout).splitlines() if "rror" in ln]
        why = lines[0] if lines else (res.stderr.strip().splitlines() or ["no message"])[-1]
        src = f" ({recipe.path})" if recipe.path else ""
        raise PctpError(f"network {recipe.name!r}{src}: {Path(cmd[0]).name} failed: {why}")


def _roundabout_xml(r: NetworkRecipe) -> tuple[str, str]:
    """A multi-lane ring of ``arms`` nodes, each with a two-way approach arm."""
    nodes, edges = ["<nodes>\n  "], ["<edges>\n  "]
    for i in range(r.arms):
        a = 2 * math.pi * i / r.arms
        rx, ry = r.ring_radius * math.cos(a), r.ring_radius * math.sin(a)
        ox, oy = (r.ring_radius + r.arm_length) * math.cos(a), (r.ring_radius + r.arm_length) * math.sin(a)
        nodes.append(f'<node id="r{i}" x="{rx:.2f}" y="{ry:.2f}" type="priority"/>\n  ')
        nodes.append(f'<node id="o{i}" x="{ox:.2f}" y="{oy:.2f}" type="priority"/>\n  ')
    for i in range(r.arms):
        j = (i + 1) % r.arms
        ring = f'<edge id="ring{i}" from="r{i}" to="r{j}" numLanes="{r.lanes}" speed="{r.speed * 0.7:.2f}"/>'
        edges.append(ring + "\n  ")
        edges.append(f'<edge id="in{i}" from="o{i}" to="r{i}" numLanes="{r.lanes}" speed="{r.speed}"/>\n  ')
        edges.append(f'<edge id="out{i}" from="r{i}" to="o{i}" numLanes="{r.lanes}" speed="{r.speed}"/>\n  ')
    ring_nodes = " ".join(f"r{i}" for i in range(r.arms))
    ring_edges = " ".join(f"ring{i}" for i in range(r.arms))
    # declared explicitly: the guess needs larger rings than a 4-arm one to fire reliably
    edges.append(f'<roundabout nodes="{ring_nodes}" edges="{ring_edges}"/>\n  ')
    return "".join(nodes) + "</nodes>\n", "".join(edges) + "</edges>\n"


def _highway_xml(r: NetworkRecipe) -> tuple[str, str]:
    """A two-way motorway (separate carriageways) with on- and off-ramps between the ramp junctions."""
    n = 2 * r.highway_ramps + 2
    xs = [r.highway_length * k / (n - 1) for k in range(n)]
    nodes, edges = ["<nodes>\n  "], ["<edges>\n  "]
    for d, y in (("e", -8.0), ("w", 8.0)):
        for k, x in enumerate(xs):
            nodes.append(f'<node id="{d}{k}" x="{x:.2f}" y="{y:.2f}" type="priority"/>\n  ')
        order = range(n - 1) if d == "e" else range(n - 1, 0, -1)
        for k in order:
            k2 = k + 1 if d == "e" else k - 1
            edges.append(f'<edge id="{d}{k}to{k2}" from="{d}{k}" to="{d}{k2}" numLanes="{max(2, r.lanes)}" '
                         f'speed="{r.highway_speed}" priority="10"/>\n  ')  # fmt: skip
        sign = -1.0 if d == "e" else 1.0
        for k in range(1, n - 1):
            # odd junctions take an on-ramp, even ones an off-ramp, in the direction of travel
            x, on = xs[k], (k % 2 == 1) if d == "e" else (k % 2 == 0)
            rx, ry = x - 300.0 * (1 if d == "e" else -1) * (1 if on else -1), y + sign * 90.0
            nodes.append(f'<node id="{d}ramp{k}" x="{rx:.2f}" y="{ry:.2f}" type="priority"/>\n  ')
            a, b = (f"{d}ramp{k}", f"{d}{k}") if on else (f"{d}{k}", f"{d}ramp{k}")
            edges.append(f'<edge id="{a}to{b}" from="{a}" to="{b}" numLanes="1" speed="{r.speed * 1.4:.2f}" '
                         f'priority="5"/>\n  ')  # fmt: skip
    return "".join(nodes) + "</nodes>\n", "".join(edges) + "</edges>\n"
