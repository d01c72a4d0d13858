"""``covcli batch``: a sweep of ``covcli run`` jobs over maps x starts x cell sizes x radii x parameters.

A sweep file (YAML) names what to vary::

    maps: [../maps/jetbot-arena.yaml]          # paths relative to the sweep file
    starts:                                    # each entry is one start set of the product
      - set: good                              #   a start set of the map (or a list of names)
      - name: single
        poses: [[-2.1, -1, 90]]                #   explicit poses x, y, heading (degrees)
      - random: 4                              #   4 robots at random joined free cells
        seed: [1, 2, 3]                        #   one start set per seed
    cell_sizes: [0.2, 0.4]                     # default: the map's
    robot_radii: [0.1]                         # default: the map's
    params:                                    # fixed stage parameters, as in `covcli run --config`
      plan: {heuristics: [vertical]}
    sweep:                                     # stage parameters to vary: a list of values each
      plan: {weights: [[0.1], [0.5]]}

Every combination is one job: one :func:`covcli.pipeline.run`, whose stages are cached, into
``RESULTS_DIR/jobs/<job id>/``. A job is finished when its ``result.json`` exists (written last,
atomically), so a sweep that was stopped resumes with the unfinished jobs only. The job id is the
hash of what determines the result (map bytes, starts, every parameter), so editing the sweep file
keeps the results of the jobs that did not change.

``results.jsonl`` and ``results.csv`` hold one row per job in sweep order: status and error, the
map and starts, every parameter, the input and artefact hashes, every metric of every stage, and,
under ``run.``, what depends on the machine and the moment (seconds and peak memory per stage,
whether it came from the cache, the worker). Everything outside ``run.`` is the same whichever
executor and however many workers ran the sweep.

Executors: local processes (``jobs`` of them; 1 runs in this process) and Dask distributed
(``pip install 'covcli[dask]'``): an existing scheduler, or a ``LocalCluster`` started for the
sweep. Workers return the job's files to this process, which writes them; the map files (and the
cache folder, if it is to be shared) must be readable at the same paths on every worker.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import re
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, field_validator, model_validator

from covcli import CovcliError, __version__
from covcli.artefacts import write_text_atomic
from covcli.canonical import sha256_of_data

#: Most jobs one sweep may expand to (a sweep of six parameters with ten values each is 10^6).
MAX_JOBS = 10_000

STAGES = ("movemap", "divide", "plan", "trajectory")
ARTEFACT_NAMES = ("movemap", "division", "plan", "trajectory")  # what each stage makes
#: Files of a job, in the order ``covcli run`` writes them; pictures only on request.
ARTEFACT_FILES = ("movemap.json", "division.json", "plan.json", "trajectory.json", "trajectory.mcap")
PICTURE_FILES = ("division.png", "plan.png")
RESULT_FILE = "result.json"


# ---------------------------------------------------------------------------------------------
# The sweep file


class _Strict(BaseModel):
    # strict: a YAML `true` is not a cell size of 1, nor "0.5" a number
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class StartSpec(_Strict):
    """One entry of ``starts``: exactly one of ``set``, ``poses``, ``random``."""

    name: str | None = None
    set: str | list[str] | None = None
    poses: list[list[float]] | None = None
    random: int | None = None
    seed: int | list[int] = 0

    @model_validator(mode="after")
    def _one_kind(self):
        given = [k for k in ("set", "poses", "random") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of 'set', 'poses', 'random'")
        if self.poses is not None:
            if not self.poses:
                raise ValueError("'poses' is empty")
            for p in self.poses:
                if len(p) not in (2, 3) or not all(math.isfinite(v) for v in p):
                    raise ValueError(f"a pose is [x, y] or [x, y, heading] of finite numbers, got {p}")
        if self.random is not None and self.random < 1:
            raise ValueError(f"'random' is a number of robots >= 1, got {self.random}")
        seeds = self.seed if isinstance(self.seed, list) else [self.seed]
        if not seeds or any(s < 0 for s in seeds):
            raise ValueError("seeds must be integers >= 0")
        if self.random is None and self.seed != 0:
            raise ValueError("'seed' goes with 'random'")
        if isinstance(self.set, list) and not self.set:
            raise ValueError("'set' is an empty list")
        return self


class SweepFile(_Strict):
    description: str | None = None
    maps: list[str]
    starts: list[StartSpec]
    cell_sizes: list[float | None] = [None]
    robot_radii: list[float | None] = [None]
    params: dict[str, dict[str, Any]] = {}
    sweep: dict[str, dict[str, list[Any]]] = {}
    pictures: bool = False

    @field_validator("maps", "starts", "cell_sizes", "robot_radii")
    @classmethod
    def _not_empty(cls, value):
        if not value:
            raise ValueError("must not be empty")
        return value

    @field_validator("sweep")
    @classmethod
    def _values_given(cls, value):
        for stage, names in value.items():
            for name, values in names.items():
                if not values:
                    raise ValueError(f"{stage}.{name}: give at least one value")
        return value


@dataclass(frozen=True)
class Job:
    """One ``covcli run``: everything that determines its result, as JSON-ready data."""

    index: int
    id: str  # readable prefix + the first 12 hex digits of the hash of what decides the result
    map_path: str  # absolute
    map_label: str  # as written in the sweep file
    map_sha256: str
    starts_label: str
    starts: list | None  # explicit poses
    start_set: str | None
    random_starts: tuple[int, int] | None
    params: dict  # every stage's parameters, defaults filled in
    swept: dict  # "stage.name" -> value, the coordinates of this job in the sweep

    def spec(self) -> dict:
        return {
            "index": self.index, "id": self.id, "map_path": self.map_path, "map_label": self.map_label,
            "map_sha256": self.map_sha256, "starts_label": self.starts_label, "starts": self.starts,
            "start_set": self.start_set,
            "random_starts": list(self.random_starts) if self.random_starts else None,
            "params": self.params, "swept": self.swept,
        }  # fmt: skip


def _one_line(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "top level"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = f"unknown key {err['loc'][-1]!r}"
        where = ".".join(str(p) for p in err["loc"][:-1]) or "top level"
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{where}: {msg}{more}"


def load_sweep(path: str | Path) -> SweepFile:
    """Read and check a sweep file; a :class:`CovcliError` of one line for anything wrong in it."""
    from covcli.input_files import load_yaml

    path = Path(path)
    data = load_yaml(path, "sweep file")
    if not isinstance(data, dict):
        raise CovcliError(f"{path}: expected a mapping with maps, starts, ...")
    try:
        return SweepFile.model_validate(data)
    except ValidationError as exc:
        raise CovcliError(f"{path}: {_one_line(exc)}") from None


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-")[:40] or "x"


def expand(
    sweep: SweepFile, base_dir: Path, sweep_name: str = "sweep", cache_dir: Path | None = None
) -> list[Job]:
    """Every job of the sweep, in order (maps, starts, cell sizes, radii, then ``sweep`` entries),
    each checked: the map exists and reads, a named start set is in it, every parameter is one a
    run can use, and on the movement map (made here once per map, cell size and radius, and put
    into the stage cache ``cache_dir`` when every check has passed, so the jobs find it there) the
    starts are on free cells, one per cell, reach every free cell (unless ``ignore_unreachable``)
    and match the shares; random starts are drawn and checked the same way."""
    from covcli.divide import check_starts, random_starts
    from covcli.maps import load_map
    from covcli.pipeline import cached_movemap, check_params, merge_params

    def fail(msg: str):
        raise CovcliError(f"{sweep_name}: {msg}")

    for stage in sweep.params:
        if stage not in STAGES:
            fail(f"params: unknown stage {stage!r} (known: {', '.join(STAGES)})")
    axes: list[tuple[str, str, list]] = []
    for stage, names in sweep.sweep.items():
        if stage not in STAGES:
            fail(f"sweep: unknown stage {stage!r} (known: {', '.join(STAGES)})")
        for name, values in names.items():
            axes.append((stage, name, values))
    for stage, name, values in (("movemap", "cell_size", sweep.cell_sizes), ("movemap", "robot_radius", sweep.robot_radii)):  # fmt: skip
        if values != [None]:
            if any(s == stage and n == name for s, n, _ in axes) or name in sweep.params.get(stage, {}):
                fail(f"movemap {name} is given twice (in {name.replace('_', ' ')}s and params/sweep)")
            axes.insert(0 if name == "cell_size" else 1, (stage, name, values))
    try:
        base = merge_params(sweep.params, {})
    except CovcliError as exc:
        fail(f"params: {exc}".replace("config: ", ""))
    for stage, name, _ in axes:
        if name not in base[stage]:
            fail(f"sweep: unknown {stage} parameter {name!r} (known: {', '.join(base[stage])})")

    maps = []
    for label in sweep.maps:
        path = (base_dir / label).resolve()
        if not path.exists():
            fail(f"map {label}: no such file")
        try:
            model = load_map(path, base["movemap"]["map_scale"])
        except CovcliError as exc:
            fail(f"map {label}: {exc}")
        maps.append((label, path, model))
    models = {(path, base["movemap"]["map_scale"]): model for _, path, model in maps}

    starts: list[tuple[str, dict]] = []
    for n, spec in enumerate(sweep.starts):
        if spec.set is not None:
            names = spec.set if isinstance(spec.set, list) else [spec.set]
            for name in names:
                label = spec.name if spec.name and len(names) == 1 else name
                starts.append((label, {"start_set": name}))
        elif spec.poses is not None:
            poses = [[float(p[0]), float(p[1]), float(p[2]) if len(p) == 3 else 0.0] for p in spec.poses]
            starts.append((spec.name or f"poses{n}", {"starts": poses}))
        else:
            seeds = spec.seed if isinstance(spec.seed, list) else [spec.seed]
            for seed in seeds:
                base_label = spec.name or f"random{spec.random}"
                starts.append((f"{base_label}-seed{seed}", {"random_starts": (spec.random, seed)}))
    labels = [s[0] for s in starts]
    dupes = sorted({x for x in labels if labels.count(x) > 1})
    if dupes:
        fail(f"starts: the name {dupes[0]!r} is used twice; give each entry its own 'name'")

    jobs: list[Job] = []
    movemaps: dict[tuple, tuple] = {}
    stores = []
    total = len(maps) * len(starts) * math.prod(len(values) for _, _, values in axes)
    if total > MAX_JOBS:
        fail(f"the sweep expands to {total:,} jobs, more than {MAX_JOBS:,}: split it into several sweeps")
    combos = list(itertools.product(*(values for _, _, values in axes))) if axes else [()]
    for (map_label, map_path, model), (starts_label, start), combo in itertools.product(maps, starts, combos):
        params = {stage: dict(values) for stage, values in base.items()}
        swept = {}
        for (stage, name, _), value in zip(axes, combo):
            params[stage][name] = value
            swept[f"{stage}.{name}"] = value
        where = f"map {map_label}, starts {starts_label}" + "".join(f", {k}={v}" for k, v in swept.items())
        try:
            check_params(params)
        except CovcliError as exc:
            fail(f"{where}: {exc}")
        if "start_set" in start and start["start_set"] not in model.start_sets:
            known = ", ".join(sorted(model.start_sets)) or "none"
            fail(f"map {map_label} has no start set {start['start_set']!r} (known: {known})")
        # the movement map (the first stage, cheap next to the others) decides what the starts can be
        mp = params["movemap"]
        if (map_path, mp["map_scale"]) not in models:  # a swept map scale
            try:
                models[(map_path, mp["map_scale"])] = load_map(map_path, mp["map_scale"])
            except CovcliError as exc:
                fail(f"{where}: {exc}")
        model = models[(map_path, mp["map_scale"])]
        mm_key = (str(map_path), mp["cell_size"], mp["robot_radius"], mp["map_scale"])
        if mm_key not in movemaps:
            try:
                movemaps[mm_key] = cached_movemap(model, mp, cache_dir)
                stores.append(movemaps[mm_key][1])
            except CovcliError as exc:
                fail(f"{where}: movemap: {exc}")
        mm = movemaps[mm_key][0]
        try:
            poses = start.get("starts") or model.start_sets.get(start.get("start_set"))
            if poses is None:
                poses = random_starts(mm, *start["random_starts"])
            check_starts(mm, poses, params["divide"]["shares"], params["divide"]["ignore_unreachable"])
        except CovcliError as exc:
            fail(f"{where}: {exc}")
        map_sha = sha256_of_data(model.source_hashes)
        key = sha256_of_data({"covcli": __version__, "map": map_sha,
                              "start": {k: list(v) if isinstance(v, tuple) else v for k, v in start.items()},
                              "params": params})  # fmt: skip
        job_id = f"{_slug(Path(map_label).stem)}-{_slug(starts_label)}-{key[:12]}"
        jobs.append(Job(
            index=len(jobs), id=job_id, map_path=str(map_path), map_label=map_label, map_sha256=map_sha,
            starts_label=starts_label, starts=start.get("starts"), start_set=start.get("start_set"),
            random_starts=start.get("random_starts"), params=params, swept=swept,
        ))  # fmt: skip
    keys = [j.id.rsplit("-", 1)[1] for j in jobs]
    if len(set(keys)) != len(keys):
        dup = next(j.id for j, k in zip(jobs, keys) if keys.count(k) > 1)
        fail(f"two jobs of the sweep are the same run ({dup}); remove the repeated values")
    for store in stores:  # every check passed: the jobs find these movement maps in the cache
        store()
    return jobs


# ---------------------------------------------------------------------------------------------
# One job (runs in a worker: a local process, this process, or a Dask worker)


def run_job(spec: dict, cache_dir: str | None, pictures: bool, artefacts: bool) -> dict:
    """Run one job; never raises. Returns ``{"row": ..., "files": {name: bytes}}``: the row of
    results.jsonl and the files to write into the job's folder. A failed job's row keeps the
    metrics of the stages that finished before the one that failed (``failed_stage``)."""
    from covcli.artefacts import content_hash, to_text
    from covcli.pipeline import RunReport, run
    from covcli.report import metrics_of

    t0 = time.perf_counter()
    row = _row_head(spec)
    files: dict[str, bytes] = {}
    report = RunReport()
    try:
        with tempfile.TemporaryDirectory(prefix="covcli-job-") as tmp:
            run(
                spec["map_path"], tmp, starts=spec["starts"], start_set=spec["start_set"],
                random_starts=tuple(spec["random_starts"]) if spec["random_starts"] else None,
                params=spec["params"], cache_dir=Path(cache_dir) if cache_dir else None, pictures=pictures,
                report=report,
            )  # fmt: skip
            for name in (ARTEFACT_FILES if artefacts else ()) + (PICTURE_FILES if pictures else ()):
                if name in report.outputs:
                    files[name] = Path(report.outputs[name]).read_bytes()
        row["status"] = "done"
    except Exception as exc:  # noqa: BLE001 - a failing job is recorded, the sweep goes on
        row["status"] = "failed"
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        row["error"] = message if isinstance(exc, CovcliError) else f"{type(exc).__name__}: {message}"
        row["failed_stage"] = next((s for s in (*STAGES, "mcap") if s not in report.cached), "pictures")
        if artefacts:  # what the finished stages made, to look at why the next one failed
            for name, artefact in report.artefacts.items():
                files[f"{name}.json"] = to_text(artefact).encode()
        if pictures:
            files.update(_pictures(report.artefacts))
    if report.starts:
        row["starts"] = report.starts
        row["robots"] = len(report.starts)
    row["hashes"] = {name: content_hash(a) for name, a in report.artefacts.items()}
    for stage, name in zip(STAGES, ARTEFACT_NAMES):
        if name in report.artefacts:
            metrics = metrics_of(report.artefacts[name])
            metrics.pop("kind", None)
            metrics.pop("version", None)
            row[stage] = metrics
    row["run"] = {
        "cached": {s: report.cached[s] for s in STAGES if s in report.cached},
        "seconds": {s: _round(report.compute_seconds[s]) for s in STAGES if s in report.compute_seconds},
        "peak_mib": {s: _mib(report.peak_bytes[s]) for s in STAGES if s in report.peak_bytes},
        "wall_seconds": _round(time.perf_counter() - t0),
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    return {"row": row, "files": files}


def _pictures(artefacts: dict) -> dict[str, bytes]:
    """division.png and plan.png of the stages that finished (a failed job's pictures)."""
    from covcli.render import png_bytes

    files = {}
    for name in ("division", "plan"):
        if name in artefacts:
            try:
                files[f"{name}.png"] = png_bytes(artefacts[name])
            except Exception:  # noqa: BLE001 - a picture is a courtesy; the row has the error
                continue
    return files


def _round(value: float | None) -> float | None:
    return None if value is None else round(float(value), 4)


def _mib(value: int | None) -> float | None:
    return None if value is None else round(value / 2**20, 1)


def _row_head(spec: dict) -> dict:
    return {
        "index": spec["index"], "job": spec["id"], "status": None, "error": None,
        "map": spec["map_label"], "map_sha256": spec["map_sha256"], "starts_label": spec["starts_label"],
        "start_set": spec["start_set"], "random_starts": spec["random_starts"],
        "starts": spec["starts"], "robots": len(spec["starts"]) if spec["starts"] else None,
        "failed_stage": None, "sweep": spec["swept"], "params": spec["params"],
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Executors: each takes (specs, run args) and yields (spec, outcome) as jobs finish.


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: leave as soon as the batch process is gone. A SIGKILLed parent runs no
    clean-up, and a worker blocked reading its job pipe would otherwise wait forever."""
    import threading

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="covcli-parent-watch", daemon=True).start()


def _local(specs: list[dict], args: tuple, jobs: int) -> Iterator[tuple[dict, dict]]:
    if jobs == 1:
        for spec in specs:
            yield spec, run_job(spec, *args)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # An interrupted batch exits without waiting for its pool (below), and the resource tracker
    # then frees the pool's semaphores itself, saying "There appear to be N leaked semaphore
    # objects" on stderr after "interrupted": noise, kept out of the tracker (a process of its own,
    # started with this process's -W options) here.
    quiet_tracker = "ignore:resource_tracker:UserWarning"
    if quiet_tracker not in sys.warnoptions:
        sys.warnoptions.append(quiet_tracker)

    def pool_of(n):
        # spawn, not fork: numba's threads and the parent's state do not survive a fork reliably
        return ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_exit_with_parent, initargs=(os.getpid(),))  # fmt: skip

    # When a worker dies (out of memory, killed) the pool fails every job it still held; those
    # are run again one at a time, each in its own process, so that only the job that kills its
    # worker is recorded as failed.
    orphans = []
    pool = pool_of(jobs)
    interrupted = False
    try:
        futures = {pool.submit(run_job, spec, *args): spec for spec in specs}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result()
            except BrokenProcessPool:
                orphans.append(futures[future])
    except (GeneratorExit, KeyboardInterrupt):
        # interrupted (Ctrl-C, SIGTERM): the running jobs are not waited for; a SIGTERM reaches
        # only this process, so its workers are stopped here
        interrupted = True
        procs = list(getattr(pool, "_processes", {}).values())
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(2.0)
            if proc.is_alive():
                proc.kill()
        # the interpreter's exit handler would wake the pool's manager thread through a pipe that
        # the shutdown below may already have closed (a traceback after "interrupted"): forget it
        import concurrent.futures.process as cfp

        getattr(cfp, "_threads_wakeups", {}).pop(getattr(pool, "_executor_manager_thread", None), None)
        raise
    finally:
        # a worker stopped in the middle of sending its result can leave the pool's result pipe
        # half-written: after an interrupt, do not wait on it (a batch once hung there for good)
        pool.shutdown(wait=not interrupted, cancel_futures=True)
    for spec in sorted(orphans, key=lambda s: s["index"]):
        pool = pool_of(1)
        try:
            outcome = pool.submit(run_job, spec, *args).result()
        except BrokenProcessPool:
            outcome = _died(spec, "the worker process died (out of memory or killed)")
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        yield spec, outcome


def _dask_connect(scheduler: str | None, jobs: int):
    """(client, cluster): a client of the given scheduler, or of a LocalCluster started here."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise CovcliError("the Dask executor needs Dask distributed: pip install 'covcli[dask]'") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as exc:
            raise CovcliError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None)  # fmt: skip
    return Client(cluster), cluster


def _dask(specs: list[dict], args: tuple, client, cluster) -> Iterator[tuple[dict, dict]]:
    from distributed import as_completed

    try:
        futures = {
            client.submit(run_job, spec, *args, key=f"covcli-{spec['id']}-{os.getpid()}", pure=False): spec
            for spec in specs
        }
        for future in as_completed(futures):
            spec = futures[future]
            try:
                outcome = future.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker and friends
                outcome = _died(spec, f"the Dask worker failed: {type(exc).__name__}: {exc}")
            yield spec, outcome
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _died(spec: dict, message: str) -> dict:
    row = _row_head(spec)
    row.update({"status": "failed", "error": message, "run": {}})
    return {"row": row, "files": {}}


# ---------------------------------------------------------------------------------------------
# The sweep


@dataclass
class SweepResult:
    jobs: int = 0
    already_done: int = 0
    computed: int = 0
    failed: int = 0
    interrupted: bool = False
    rows: list[dict] = field(default_factory=list)
    results_csv: Path | None = None
    results_jsonl: Path | None = None


def _read_result(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("status") in ("done", "failed") else None


def run_sweep(
    sweep_path: str | Path,
    out_dir: str | Path,
    jobs: int = 1,
    executor: str = "local",
    scheduler: str | None = None,
    cache_dir: Path | None = None,
    pictures: bool | None = None,
    artefacts: bool = True,
    retry_failed: bool = False,
    progress: Callable[[dict], None] | None = None,
) -> SweepResult:
    """Run every unfinished job of a sweep file into ``out_dir`` and write results.csv/.jsonl.

    ``progress`` is called after each job with a dict (done, failed, total, job row, seconds left).
    """
    sweep_path = Path(sweep_path)
    sweep = load_sweep(sweep_path)
    check_options(jobs, executor, scheduler)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise CovcliError(f"{out} exists and is not a folder")
    if cache_dir is not None and Path(cache_dir).exists() and not Path(cache_dir).is_dir():
        raise CovcliError(f"cache folder {cache_dir} exists and is not a folder")
    all_jobs = expand(sweep, sweep_path.parent, str(sweep_path), cache_dir)
    pictures = sweep.pictures if pictures is None else pictures

    result = SweepResult(jobs=len(all_jobs))
    rows: dict[int, dict] = {}
    todo = []
    for job in all_jobs:
        folder = out / "jobs" / job.id
        old = _read_result(folder / RESULT_FILE)
        if old is None and (out / "jobs").is_dir():  # the same run under an older name?
            moved = sorted((out / "jobs").glob(f"*-{job.id.rsplit('-', 1)[1]}"))
            if moved:
                old = _read_result(moved[0] / RESULT_FILE)
                if old is not None:
                    os.replace(moved[0], folder)
        wanted = (ARTEFACT_FILES if artefacts else ()) + (PICTURE_FILES if pictures else ())
        missing = (
            old is not None and old["status"] == "done" and not all((folder / f).is_file() for f in wanted)
        )
        if old is not None and not missing and not (retry_failed and old["status"] == "failed"):
            # the same run may sit elsewhere, or under other names, in an edited sweep
            head = _row_head(job.spec())
            old.update({k: head[k] for k in ("index", "job", "map", "starts_label", "sweep")})
            rows[job.index] = old
            result.already_done += 1
            result.failed += old["status"] == "failed"
        else:
            todo.append(job.spec())
    client = cluster = None
    if executor == "dask" and todo:  # before anything is written: an unreachable scheduler leaves no trace
        client, cluster = _dask_connect(scheduler, jobs)
    try:
        (out / "jobs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CovcliError(f"cannot make the results folder {out}: {exc.strerror}") from None
    write_text_atomic(out / "sweep.json", json.dumps({"sweep": str(sweep_path), "covcli": __version__,
                                                      "jobs": [j.spec() for j in all_jobs]}, indent=1) + "\n")  # fmt: skip
    args = (str(cache_dir) if cache_dir else None, pictures, artefacts)
    t_start = time.monotonic()
    last_write = t_start
    stream = _dask(todo, args, client, cluster) if client is not None else _local(todo, args, jobs)
    try:
        for spec, outcome in stream:
            row = outcome["row"]
            folder = out / "jobs" / spec["id"]
            folder.mkdir(parents=True, exist_ok=True)
            for name, blob in outcome["files"].items():
                write_text_atomic(folder / name, blob)
            # in the row's own key order, so that a resumed sweep's tables have a fresh one's columns
            write_text_atomic(folder / RESULT_FILE, json.dumps(row, indent=1) + "\n")
            rows[spec["index"]] = row
            result.computed += 1
            result.failed += row["status"] == "failed"
            if progress is not None:
                elapsed = time.monotonic() - t_start
                left = elapsed / result.computed * (len(todo) - result.computed)
                progress({"done": len(rows), "failed": result.failed, "total": len(all_jobs), "row": row,
                          "seconds_left": left})  # fmt: skip
            if time.monotonic() - last_write > 5.0:  # a long sweep's tables stay readable as it runs
                _write_tables(out, rows)
                last_write = time.monotonic()
    except KeyboardInterrupt:
        result.interrupted = True
        close = getattr(stream, "close", None)
        if close is not None:
            close()
    result.rows = [rows[i] for i in sorted(rows)]
    result.results_csv, result.results_jsonl = _write_tables(out, rows)
    return result


def check_options(jobs: int, executor: str, scheduler: str | None) -> None:
    """The executor options, checked before anything runs (also by ``--dry-run``)."""
    if executor not in ("local", "dask"):
        raise CovcliError(f"executor must be 'local' or 'dask', not {executor!r}")
    if not (isinstance(jobs, int) and jobs >= 1):
        raise CovcliError(f"--jobs must be >= 1, got {jobs}")
    if scheduler and executor != "dask":
        raise CovcliError("--scheduler goes with --executor dask")


def _write_tables(out: Path, rows: dict[int, dict]) -> tuple[Path, Path]:
    ordered = [rows[i] for i in sorted(rows)]
    jsonl = "".join(json.dumps(r, sort_keys=True) + "\n" for r in ordered)
    write_text_atomic(out / "results.jsonl", jsonl)
    write_text_atomic(out / "results.csv", results_csv_text(ordered))
    return out / "results.csv", out / "results.jsonl"


FIRST_COLUMNS = ("index", "job", "status", "error", "failed_stage", "map", "starts_label", "robots")


def flatten(row: dict, prefix: str = "") -> dict:
    """Nested dicts become ``a.b`` columns; lists become their JSON text."""
    flat = {}
    for key, value in row.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        elif isinstance(value, (list, tuple)):
            flat[name] = json.dumps(value, separators=(",", ":"), sort_keys=True)
        else:
            flat[name] = value
    return flat


def results_csv_text(rows: list[dict]) -> str:
    """The CSV of result rows: the columns of every row (first-seen order, ``run.`` columns last)."""
    flats = [flatten(r) for r in rows]
    columns: list[str] = [c for c in FIRST_COLUMNS if any(c in f for f in flats)]
    for f in flats:
        columns += [c for c in f if c not in columns and not c.startswith("run.")]
    for f in flats:
        columns += [c for c in f if c not in columns]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for f in flats:
        writer.writerow(["" if f.get(c) is None else _cell(f.get(c)) for c in columns])
    return buf.getvalue()


def _cell(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


__all__ = [
    "load_sweep",
    "expand",
    "run_job",
    "run_sweep",
    "results_csv_text",
    "flatten",
    "Job",
    "SweepResult",
]
