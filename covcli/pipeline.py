"""``covcli run``: every stage from a map file to trajectories, pictures and an MCAP file, cached.

Each stage's result is stored under a content-addressed key: the sha256 of the RFC 8785 text of
(stage name, stage version, covcli version, the stage's parameters, the hashes of its inputs).
The inputs of the first stage are the map file's bytes (and its image's, for ROS maps); the input
of every later stage is the content hash of the artefact before it. So a second run with the same
inputs computes nothing, and changing one planner option recomputes only ``plan`` and what
follows. A cached result is the same text a fresh run writes, byte for byte.

The cache lives in ``--cache-dir`` (default ``$COVCLI_CACHE`` or ``~/.cache/covcli``) as
``<key[:2]>/<key>.<ext>`` with the sha256 of those bytes beside it, written atomically, so parallel
runs (``make -j``) can share it and a damaged entry is recomputed. Outputs are written into the
output folder only after every stage has run, each atomically: an interrupted run leaves no
half-written file.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from covcli import CovcliError, __version__, _memory
from covcli.artefacts import (
    content_hash,
    current_umask,
    parse_artefact,
    remembered_hashes,
    to_text,
    write_text_atomic,
)
from covcli.canonical import sha256_of_bytes, sha256_of_data

#: Parameters of every stage, with their defaults; a YAML config may set them per stage.
DEFAULTS: dict[str, dict] = {
    "movemap": {"cell_size": None, "robot_radius": None, "map_scale": None},
    "divide": {
        "distance": "geodesic", "connectivity": "bfs", "update": "offset", "repair": True, "max_iter": 2000,
        "second_run_iter": 1000, "final_iter": 12000, "dcells": 2, "c": 0.1, "cc_variation": 0.01,
        "random_level": 0.0001, "seed": 0, "shares": None, "ignore_unreachable": False, "balance": "cells",
    },
    "plan": {"planner": "improved", "heuristics": None, "weights": None, "time_limit": None},
    "trajectory": {"speed": 0.1, "dt": 0.02, "max_turn_rate": None, "smooth": None, "clearance": 0.0},
    "mcap": {"rate": 20.0},  # covcli.mcap_io.DEFAULT_RATE: poses per second between knots
}  # fmt: skip


#: What the division balances: the cells (the report) or the robots' mission times (covcli.team).
BALANCES = ("cells", "time")
#: Divide parameters that are not DarpParams fields.
_NOT_DARP = ("shares", "ignore_unreachable", "balance")


def default_cache_dir() -> Path:
    env = os.environ.get("COVCLI_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "covcli"


def planning_turn_rate(max_turn_rate: float | None) -> float:
    """The turn rate (deg/s) the improved planner and the time balance price turns at: the
    trajectory's, or 90 deg/s (a JetBot turning in place) when it has none."""
    return float(max_turn_rate or 90.0)


def merge_params(config: dict | None, overrides: dict[str, dict]) -> dict[str, dict]:
    """Defaults, then the config file's sections, then explicit options (None = not given)."""
    params = {stage: dict(values) for stage, values in DEFAULTS.items()}
    for stage, values in (config or {}).items():
        if stage in ("starts", "start_set"):
            continue
        if stage not in params or not isinstance(values, dict):
            raise CovcliError(
                f"config: unknown section {stage!r} (known: {', '.join(params)}, starts, start_set)"
            )
        unknown = set(values) - set(params[stage])
        if unknown:
            raise CovcliError(f"config: unknown {stage} parameter(s) {sorted(unknown)}")
        params[stage].update(values)
    for stage, values in overrides.items():
        params[stage].update({k: v for k, v in values.items() if v is not None})
    return params


def check_params(params: dict[str, dict]) -> None:
    """Refuse stage parameters no run could use (a negative cell size, an unknown heuristic, ...),
    without any map: ``covcli batch`` checks every job this way before the first one starts."""
    from covcli.divide.darp import DarpParams
    from covcli.divide.darp import check_params as check_darp
    from covcli.plan.heuristics import candidates
    from covcli.trajectory import check_params as check_trajectory

    def number(stage, name, value, lo, strict):
        if value is None:
            return
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = ok and value == value and value not in (float("inf"), float("-inf"))
        if not ok or (value <= lo if strict else value < lo):
            raise CovcliError(
                f"{stage}: {name} must be a number {'>' if strict else '>='} {lo}, got {value!r}"
            )

    mp = params["movemap"]
    number("movemap", "cell_size", mp["cell_size"], 0, True)
    number("movemap", "robot_radius", mp["robot_radius"], 0, False)
    number("movemap", "map_scale", mp["map_scale"], 0, True)
    dp = params["divide"]
    if dp["balance"] not in BALANCES:
        raise CovcliError(
            f"divide: balance must be {' or '.join(map(repr, BALANCES))}, not {dp['balance']!r}"
        )
    fields = {k: v for k, v in dp.items() if k not in _NOT_DARP}
    for name, value in fields.items():
        default = getattr(DarpParams, name)
        if isinstance(default, bool) and not isinstance(value, bool):
            raise CovcliError(f"divide: {name} must be true or false, got {value!r}")
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise CovcliError(f"divide: {name} must be a number, got {value!r}")
            if isinstance(default, int) and not isinstance(default, float) and value != int(value):
                raise CovcliError(f"divide: {name} must be a whole number, got {value!r}")
        if isinstance(default, str) and not isinstance(value, str):
            raise CovcliError(f"divide: {name} must be a word, got {value!r}")
    darp = DarpParams(**fields)
    for name, known in (("distance", ("geodesic", "euclidean")), ("connectivity", ("bfs", "euclidean")),
                        ("update", ("offset", "darp"))):  # fmt: skip
        if getattr(darp, name) not in known:
            raise CovcliError(
                f"divide: {name} must be {' or '.join(map(repr, known))}, not {getattr(darp, name)!r}"
            )
    try:
        check_darp(darp)
    except CovcliError as exc:
        raise CovcliError(f"divide: {exc}") from None
    if not isinstance(dp["ignore_unreachable"], bool):
        raise CovcliError(
            f"divide: ignore_unreachable must be true or false, got {dp['ignore_unreachable']!r}"
        )
    shares = dp["shares"]
    if shares is not None and (
        not isinstance(shares, (list, tuple))
        or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < float("inf") for v in shares
        )
    ):
        raise CovcliError(f"divide: shares must be a list of positive numbers, got {shares!r}")
    pp = params["plan"]
    from covcli.plan import PLANNERS, check_time_limit

    if pp["planner"] not in PLANNERS:
        raise CovcliError(
            f"plan: planner must be one of {', '.join(map(repr, PLANNERS))}, not {pp['planner']!r}"
        )
    for name in ("heuristics", "weights"):
        if pp[name] is not None and not isinstance(pp[name], (list, tuple)):
            raise CovcliError(f"plan: {name} must be a list, got {pp[name]!r}")
    if pp["weights"] is not None and not all(
        isinstance(w, (int, float)) and not isinstance(w, bool) for w in pp["weights"]
    ):
        raise CovcliError(f"plan: weights must be numbers, got {pp['weights']!r}")
    try:
        candidates(pp["heuristics"], pp["weights"])
    except CovcliError as exc:
        raise CovcliError(f"plan: {exc}") from None
    try:
        check_time_limit(pp.get("time_limit"), "time_limit")
    except CovcliError as exc:
        raise CovcliError(f"plan: {exc}") from None
    tp = params["trajectory"]
    for name in ("speed", "dt", "max_turn_rate", "smooth", "clearance"):
        value = tp[name]
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise CovcliError(f"trajectory: {name} must be a number, got {value!r}")
    try:
        check_trajectory(tp["speed"], tp["dt"], tp["max_turn_rate"], tp["smooth"], tp["clearance"])
    except CovcliError as exc:
        raise CovcliError(f"trajectory: {exc}") from None
    from covcli.mcap_io import check_rate

    try:
        check_rate(params["mcap"]["rate"])
    except CovcliError as exc:
        raise CovcliError(f"mcap: {exc}") from None


@dataclass
class RunReport:
    outputs: dict[str, Path] = field(default_factory=dict)
    cached: dict[str, bool] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    #: seconds the stage took when it was computed (this run, or the run that filled the cache)
    compute_seconds: dict[str, float] = field(default_factory=dict)
    #: peak resident memory of the process while the stage was computed (bytes; see covcli._memory)
    peak_bytes: dict[str, int] = field(default_factory=dict)
    keys: dict[str, str] = field(default_factory=dict)
    artefacts: dict[str, object] = field(default_factory=dict)
    starts: list = field(default_factory=list)


class _Cache:
    """Content-addressed store: each entry's bytes and, beside them, their sha256, so a damaged
    entry (a crash of another process, a full disk, a hand edit) is noticed and recomputed."""

    def __init__(self, folder: Path | None):
        self.folder = folder
        self.damaged: list[Path] = []

    def path(self, key: str, ext: str) -> Path:
        return self.folder / key[:2] / f"{key}.{ext}"

    @staticmethod
    def seal(key: str, blob: bytes) -> str:
        """What the ``.sha256`` file holds: the sha256 of the key and the bytes together, so an
        entry copied under another key (with its seal) does not pass either."""
        return sha256_of_bytes(key.encode("ascii") + b"\n" + blob)

    def get(self, key: str, ext: str) -> bytes | None:
        """The stored bytes, or None when absent, unreadable or damaged (their seal no longer matches)."""
        if self.folder is None:
            return None
        p = self.path(key, ext)
        check = p.with_name(p.name + ".sha256")
        try:
            if not (p.is_file() and check.is_file()):
                return None
            blob = p.read_bytes()
            sealed = check.read_bytes().decode("ascii").strip() == self.seal(key, blob)
        except (OSError, ValueError):
            sealed = False
        if not sealed:
            self.damaged.append(p)
            return None
        return blob

    def put(self, key: str, ext: str, blob: bytes, meta: dict | None = None) -> None:
        if self.folder is None:
            return
        p = self.path(key, ext)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CovcliError(
                f"cannot write to the cache folder {self.folder}: {exc.strerror or exc}"
            ) from None
        if meta is not None:  # before the entry: an entry without its meta is still usable
            write_text_atomic(p.with_name(p.name + ".meta.json"), json.dumps(meta, sort_keys=True) + "\n")
        write_text_atomic(p, blob)
        write_text_atomic(p.with_name(p.name + ".sha256"), self.seal(key, blob) + "\n")

    def verified(self, key: str, ext: str, check: Callable[[bytes], object] | None):
        """(bytes, what ``check`` made of them) of a usable entry, else (None, None). ``check``
        raises CovcliError for an entry that is whole but not what the key says (another kind,
        another run's artefact, an old format): such an entry counts as damaged and is recomputed."""
        blob = self.get(key, ext)
        if blob is None or check is None:
            return blob, None
        try:
            return blob, check(blob)
        except CovcliError:
            self.damaged.append(self.path(key, ext))
            return None, None

    def meta(self, key: str, ext: str) -> dict:
        """How the entry was computed (seconds, peak memory), or {} when not recorded or unusable."""
        if self.folder is None:
            return {}
        p = self.path(key, ext)
        try:
            data = json.loads(p.with_name(p.name + ".meta.json").read_text())
        except (OSError, ValueError, RecursionError):
            return {}
        if not isinstance(data, dict):
            return {}
        meta = {}
        seconds, peak = data.get("seconds"), data.get("peak_bytes")
        if isinstance(seconds, (int, float)) and not isinstance(seconds, bool) and 0 <= seconds < 1e9:
            meta["seconds"] = float(seconds)
        if isinstance(peak, int) and not isinstance(peak, bool) and 0 <= peak < 2**62:
            meta["peak_bytes"] = peak
        return meta


#: Stage parameters whose None the stage replaces by a value of its own (and records that value):
#: the map's cell size and radius, equal shares, every heuristic and weight.
RESOLVED_DEFAULTS = frozenset({"cell_size", "robot_radius", "shares", "heuristics", "weights"})


def artefact_check(kind: str, inputs: dict, params: dict, map_name: str | None = None):
    """A cache check for a JSON stage: the entry parses as an artefact of ``kind`` whose inputs are
    ``inputs`` and whose recorded parameters agree with every given (not None) stage parameter."""
    from covcli.canonical import dumps_jcs

    def check(blob: bytes):
        artefact = parse_artefact(blob, "cache entry", expect=kind)
        if artefact.inputs != inputs:
            raise CovcliError("cache entry made from other inputs")
        for name, value in params.items():
            if name not in artefact.params:
                continue
            if value is None and name in RESOLVED_DEFAULTS:
                continue  # None asks the stage for its default; the artefact records the value it took
            if dumps_jcs(artefact.params[name]) != dumps_jcs(value):
                raise CovcliError(f"cache entry made with another {name}")
        if map_name is not None and artefact.map.name != map_name:
            raise CovcliError("cache entry made from a map of another name")
        return artefact

    return check


#: Version of the MCAP stage's output: 3 since its pose messages are fixed-width JSON rows
#: (covcli.mcap_file), so files cached before are made again.
MCAP_STAGE_VERSION = 3
#: Version of the pictures' cache entries.
PICTURE_VERSION = 2


def mcap_check(trajectory_blob: bytes):
    """A cache check for the MCAP file: readable, and it carries this very trajectory."""

    def check(blob: bytes):
        import io

        from mcap.reader import make_reader

        try:
            reader = make_reader(io.BytesIO(blob), validate_crcs=True)
            carried = [a.data for a in reader.iter_attachments() if a.name == "trajectory.json"]
        except Exception:  # noqa: BLE001 - the mcap reader raises many kinds for a damaged file
            raise CovcliError("cache entry is not a readable MCAP file") from None
        if carried != [trajectory_blob]:
            raise CovcliError("cache entry is the MCAP file of another trajectory")
        return None

    return check


def png_check(source_hash: str):
    """A cache check for a picture: a PNG stamped with the content hash it was drawn from."""

    def check(blob: bytes):
        from covcli.render import png_source

        if png_source(blob) != source_hash:
            raise CovcliError("cache entry is not the picture of this artefact")
        return None

    return check


def movemap_inputs(map_model) -> dict:
    """What the movemap key depends on: the bytes read (map file, image) and the map's name,
    which the artefact records (the file stem when the map has no name of its own)."""
    return {**map_model.source_hashes, "name": map_model.name}


def stage_key(stage: str, version: int, params: dict, inputs: dict) -> str:
    return sha256_of_data({"stage": stage, "stage_version": version, "covcli": __version__,
                           "params": params, "inputs": inputs})  # fmt: skip


def cached_movemap(map_model, movemap_params: dict, cache_dir: Path | None):
    """(movement map, store): the movement map ``run`` would make from this map and these movemap
    parameters, read from the cache when it is there; ``store()`` puts a freshly computed one into
    the cache entry ``run`` will look for (``covcli batch`` calls it once its checks have passed, so
    a refused sweep writes nothing and the jobs do not compute the map again)."""
    from covcli import movemap as movemap_stage

    cache = _Cache(cache_dir)
    key = stage_key("movemap", movemap_stage.STAGE_VERSION, movemap_params, movemap_inputs(map_model))
    check = artefact_check("covcli.movemap", map_model.source_hashes, movemap_params, map_model.name)
    blob, movemap = cache.verified(key, "json", check)
    if blob is not None:
        return movemap, lambda: None
    t0 = time.perf_counter()
    _memory.reset_peak()
    movemap = movemap_stage.movement_map(
        map_model, movemap_params["cell_size"], movemap_params["robot_radius"]
    )
    blob = to_text(movemap).encode()
    meta = {"seconds": time.perf_counter() - t0, "peak_bytes": _memory.peak_bytes()}
    return movemap, lambda: cache.put(key, "json", blob, meta)


@remembered_hashes()  # (each artefact is hashed once in a run: it is many stages' and files' input)
def run(
    map_path: str | Path,
    out_dir: str | Path,
    starts: list | None = None,
    start_set: str | None = None,
    random_starts: tuple[int, int] | None = None,
    params: dict[str, dict] | None = None,
    cache_dir: Path | None = None,
    pictures: bool = True,
    log: Callable[[str], None] | None = None,
    report: RunReport | None = None,
    warn: Callable[[str], None] | None = None,
    on_stage: Callable[[str], None] | None = None,
) -> RunReport:
    """Run movemap, divide, plan and trajectory (plus MCAP and pictures) into ``out_dir``.

    ``on_stage(name)`` is called when a stage starts computing (not when it comes from the cache),
    for a live line on a terminal; ``log`` gets a line when each stage is done.

    The robots start at ``starts`` (poses), at the map's start set ``start_set``, or at
    ``random_starts = (n, seed)``: n random joined free cells of the movement map
    (:func:`covcli.divide.random_starts`). The report says, per stage, whether it came from the
    cache, how long it took and its peak memory when computed; pass ``report`` to keep what the
    finished stages produced when a later one fails.
    """
    from covcli import divide as divide_stage
    from covcli import movemap as movemap_stage
    from covcli import plan as plan_stage
    from covcli import trajectory as trajectory_stage
    from covcli.maps import load_map

    params = params or merge_params(None, {})
    check_params(params)  # everything is checked before the first stage runs or any file is made
    out = check_output_folder(out_dir)
    if cache_dir is not None:
        check_folder(Path(cache_dir), "use cache folder")
    cache = _Cache(cache_dir)
    report = RunReport() if report is None else report
    say = log or (lambda _msg: None)

    def stage(name: str, version: int, stage_params: dict, inputs: dict, compute: Callable, ext: str = "json",
              check: Callable | None = None, key_inputs: dict | None = None):  # fmt: skip
        """(key, bytes, parsed artefact or None) of a stage, from the cache when a usable entry is there."""
        key = stage_key(name, version, stage_params, key_inputs or inputs)
        t0 = time.perf_counter()
        blob, parsed = cache.verified(key, ext, check)
        hit = blob is not None
        if cache.damaged:
            say(f"{name}: cache entry {cache.damaged.pop()} was damaged; recomputing")
        if hit:
            meta = cache.meta(key, ext)
        else:
            if on_stage is not None:
                on_stage(name)
            _memory.reset_peak()
            blob = compute()
            meta = {"seconds": time.perf_counter() - t0, "peak_bytes": _memory.peak_bytes()}
            cache.put(key, ext, blob, meta)
        report.cached[name] = hit
        report.seconds[name] = time.perf_counter() - t0
        report.keys[name] = key
        if "seconds" in meta:
            report.compute_seconds[name] = float(meta["seconds"])
        if "peak_bytes" in meta:
            report.peak_bytes[name] = int(meta["peak_bytes"])
        say(f"{name}: {'cached' if hit else f'computed in {report.seconds[name]:.2f} s'}")
        return key, blob, parsed

    def json_stage(name, version, stage_params, inputs, compute, kind, **extra):
        """stage() for a stage whose ``compute`` returns an artefact: (key, its text, the artefact),
        the artefact as made (no second parse of what was just written) or as read from the cache."""
        check = artefact_check(kind, inputs, stage_params, extra.pop("map_name", None))
        made = []

        def compute_text() -> bytes:
            made.append(compute())
            return to_text(made[0]).encode()

        key, blob, parsed = stage(name, version, stage_params, inputs, compute_text, check=check, **extra)
        return key, blob, parsed if parsed is not None else made[0]

    map_model = load_map(map_path, params["movemap"]["map_scale"])
    for message in map_model.warnings:
        if warn is not None:
            warn(message)
    if sum(v is not None for v in (starts, start_set, random_starts)) != 1:
        raise CovcliError("give exactly one of --starts, --start-set (or 'starts'/'start_set' in the config)")
    if start_set is not None and start_set not in map_model.start_sets:
        known = ", ".join(sorted(map_model.start_sets)) or "none"
        raise CovcliError(f"no start set {start_set!r} in {map_path} (known: {known})")
    mp = params["movemap"]
    _, mm_blob, movemap = json_stage("movemap", movemap_stage.STAGE_VERSION, mp, map_model.source_hashes,
                                     lambda: movemap_stage.movement_map(map_model, mp["cell_size"], mp["robot_radius"]),
                                     "covcli.movemap",
                                     key_inputs=movemap_inputs(map_model), map_name=map_model.name)  # fmt: skip
    report.artefacts["movemap"] = movemap
    empty = movemap_stage.no_free_cell_warning(movemap)
    if empty and warn is not None:
        warn(empty)

    if random_starts is not None:
        starts = divide_stage.random_starts(movemap, *random_starts)
    if start_set is not None:
        if start_set not in movemap.start_sets:
            known = ", ".join(sorted(movemap.start_sets)) or "none"
            raise CovcliError(f"no start set {start_set!r} in {map_path} (known: {known})")
        starts = [tuple(p) for p in movemap.start_sets[start_set]]
    dp = dict(params["divide"])
    d_params = {**dp, "starts": [list(map(float, s)) for s in starts]}
    pp = dict(params["plan"])
    if pp.get("time_limit") is None:  # no limit: the plan's cache key and params as before it existed
        pp.pop("time_limit", None)
    tp = params["trajectory"]
    robot_model = {"speed": float(tp["speed"]), "turn_rate": planning_turn_rate(tp["max_turn_rate"])}
    if (
        pp["planner"] == "improved"
    ):  # it makes the trajectory stage's robot quick (turn rate: 90 deg/s if none)
        pp.update(robot_model)
    if dp["balance"] == "time":  # the division then depends on the planner, the robot and the waits too
        d_params["balanced_with"] = {**pp, **robot_model, "trajectory": dict(tp)}

    def compute_division():
        from covcli import _jit
        from covcli.divide.darp import DarpParams
        from covcli.plan import expected_work

        # a run that will compile its kernels for the plan does so before the division too
        free = sum(map(sum, movemap.free))
        _jit.expect(divide_stage.expected_work(free, len(starts)) + expected_work(free, pp["planner"]))
        fields = {k: v for k, v in dp.items() if k not in _NOT_DARP}

        def cells_balanced(shares):
            return divide_stage.divide(movemap, starts, shares=shares, params=DarpParams(**fields),
                                       ignore_unreachable=dp["ignore_unreachable"], warn=say)  # fmt: skip

        if dp["balance"] != "time":
            return cells_balanced(dp["shares"])
        from covcli.team import balance_with_planner

        model = {k: tp[k] for k in ("speed", "dt", "max_turn_rate", "smooth", "clearance")}
        return balance_with_planner(movemap, cells_balanced, pp["planner"], robot_model["speed"],
                                    robot_model["turn_rate"], heuristics=pp["heuristics"], weights=pp["weights"],
                                    shares=dp["shares"], progress=say, trajectory_model=model,
                                    time_limit=pp.get("time_limit"))  # fmt: skip

    _, d_blob, division = json_stage("divide", divide_stage.STAGE_VERSION, d_params,
                                     {"movemap": content_hash(movemap)}, compute_division, "covcli.division")  # fmt: skip
    report.artefacts["division"] = division
    unfair = divide_stage.unfair_warning(division)
    if unfair and warn is not None:  # also when the division came from the cache
        warn(unfair)
    report.starts = [list(map(float, s)) for s in starts]

    extra = {k: pp[k] for k in ("speed", "turn_rate", "time_limit") if k in pp}
    _, p_blob, plan = json_stage("plan", plan_stage.STAGE_VERSION, pp, {"division": content_hash(division)},
                                 lambda: plan_stage.plan(division, planner=pp["planner"], heuristics=pp["heuristics"],
                                                         weights=pp["weights"], **extra), "covcli.plan")  # fmt: skip
    report.artefacts["plan"] = plan
    drawing = _draw_in_background(cache, {"division.png": division, "plan.png": plan}) if pictures else {}

    t_key, t_blob, traj = json_stage("trajectory", trajectory_stage.STAGE_VERSION, tp, {"plan": content_hash(plan)},
                                     lambda: trajectory_stage.trajectory(plan, tp["speed"], tp["dt"], tp["max_turn_rate"], tp["smooth"], tp["clearance"]),
                                     "covcli.trajectory")  # fmt: skip
    report.artefacts["trajectory"] = traj
    long_mission = trajectory_stage.long_mission_warning(traj)
    if long_mission and warn is not None:
        warn(long_mission)
    if traj.waits or traj.detours:  # also when the trajectory came from the cache
        cost = traj.makespan - (traj.makespan_without_waits or traj.makespan)
        say(f"trajectory: robots kept apart by {len(traj.waits)} wait(s) of {sum(w.duration for w in traj.waits):.1f} s"
            + (f" and {len(traj.detours)} detour(s)" if traj.detours else "")
            + f", makespan +{cost:.1f} s")  # fmt: skip

    def compute_mcap():
        import tempfile

        from covcli.mcap_io import write_mcap

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "t.mcap"
            write_mcap(path, plan, traj, {"plan.json": p_blob, "trajectory.json": t_blob}, rate=mp["rate"])
            return path.read_bytes()

    mp = params["mcap"]
    _, mcap_blob, _ = stage(
        "mcap",
        MCAP_STAGE_VERSION,
        dict(mp),
        {"trajectory": t_key},
        compute_mcap,
        ext="mcap",
        check=mcap_check(t_blob),
    )

    from covcli.mcap_io import foxglove_layout

    layout = (json.dumps(foxglove_layout(traj), indent=1, sort_keys=True) + "\n").encode()
    files = {"movemap.json": mm_blob, "division.json": d_blob, "plan.json": p_blob,
             "trajectory.json": t_blob, "trajectory.mcap": mcap_blob, "foxglove-layout.json": layout}  # fmt: skip
    if pictures:
        from covcli.render import png_bytes

        for name, artefact in (("division.png", division), ("plan.png", plan)):
            source = content_hash(artefact)
            drawn = drawing.get(name)
            _, files[name], _ = stage(name, PICTURE_VERSION, {}, {"artefact": source},
                                      lambda drawn=drawn, artefact=artefact: drawn.result() if drawn else png_bytes(artefact),
                                      ext="png", check=png_check(source))  # fmt: skip
    write_folder(out, files)
    report.outputs.update({name: out / name for name in files})
    return report


def _draw_in_background(cache: _Cache, artefacts: dict) -> dict:
    """{picture name: future of its PNG} for the pictures the cache does not hold, drawn in threads
    while the trajectory and MCAP stages run (the drawing and the PNG's compression release the
    GIL for much of their time: on the arena at 0.2 m the run waits 0.06 s for them at the end,
    and the whole process is 0.09 s quicker, median of 10). The two threads' malloc arenas stay
    resident afterwards (about 58 MiB; one thread keeps none but saves a third as much time),
    which costs nothing here: the run ends with its pictures."""
    from concurrent.futures import ThreadPoolExecutor

    from covcli.render import png_bytes

    todo = {}
    for name, artefact in artefacts.items():
        key = stage_key(name, PICTURE_VERSION, {}, {"artefact": content_hash(artefact)})
        if cache.folder is None or not cache.path(key, "png").is_file():
            todo[name] = artefact
    if not todo:
        return {}
    pool = ThreadPoolExecutor(len(todo), thread_name_prefix="covcli-picture")
    drawn = {name: pool.submit(png_bytes, artefact) for name, artefact in todo.items()}
    pool.shutdown(wait=False)  # the threads end with their pictures; nothing else is queued
    return drawn


def check_output_folder(out_dir: str | Path) -> Path:
    """The output folder of a run, refused before any work when it cannot be one."""
    if str(out_dir) == "-":
        raise CovcliError("a run writes a folder of files: give -o a folder name, not '-'")
    out = Path(out_dir)
    check_folder(out, "make folder")
    return out


def check_folder(folder: Path, doing: str) -> None:
    """CovcliError unless ``folder`` is a writable folder or could be made as one (nothing is made)."""
    try:
        if folder.exists() and not folder.is_dir():
            raise CovcliError(f"cannot {doing} {folder}: it exists and is not a folder")
        ancestor = folder
        while not ancestor.exists() and ancestor != ancestor.parent:
            if ancestor.is_symlink():
                raise CovcliError(f"cannot {doing} {folder}: {ancestor} is a symbolic link to nothing")
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise CovcliError(f"cannot {doing} {folder}: {ancestor} is not a folder")
        if not os.access(ancestor, os.W_OK | os.X_OK) or str(ancestor.resolve()).startswith(
            ("/proc", "/sys")
        ):
            raise CovcliError(f"cannot {doing} {folder}: {ancestor} is not writable")
    except OSError as exc:
        raise CovcliError(f"cannot {doing} {folder}: {exc.strerror or exc}") from None


def write_folder(out: Path, files: dict[str, bytes]) -> None:
    """Put a run's files into ``out`` so that no reader ever sees part of the set.

    Everything is written into a hidden folder beside ``out`` first. A new ``out`` is that folder
    renamed (one atomic step); an existing one gets each file by an atomic rename, after every
    file has been written, so an interruption leaves the old set or, for microseconds, a mix of
    whole files, never a half-written file or a new set without its pictures."""
    import shutil
    import tempfile

    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        for name, blob in files.items():
            write_text_atomic(staging / name, blob)
        os.chmod(staging, 0o777 & ~current_umask())  # mkdtemp makes 0700; the folder gets the usual mode
        if not out.exists():
            try:
                os.rename(staging, out)
                return
            except OSError:  # made meanwhile by another run: fall back to file by file
                pass
        out.mkdir(exist_ok=True)
        for name in files:
            os.replace(staging / name, out / name)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
