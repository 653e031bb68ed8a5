"""Parameter sweeps of the simulated experiment, on local processes or on Ray.

:func:`sweep` runs :func:`vfixtures.run_experiment` once per cell of a grid (the
Cartesian product of the grid's value lists), each cell in its own worker process,
and gathers every cell's trials into one table. A cell that fails (a setting out of
range, a scene that no longer loads with the cell's margin, a worker process that
dies) is reported in :attr:`SweepResult.failures`; it neither aborts the sweep nor
disappears from it.

Grid axes are the names of :func:`vfixtures.setting_names` (``k_d``, ``k``,
``margin_m``, ``tool_stiffness_n_per_m``, ``time_limit_s``, ...), plus two special
axes: ``subject`` (subject indices, ``0 .. subjects-1``: the cell runs that subject
only, the same trials bit for bit as in the full experiment) and ``seed`` (the
experiment seed). Cells are numbered in :func:`itertools.product` order of the grid's
axes (the first axis varies slowest).

>>> import vfixtures
>>> scene = vfixtures.bundled_scene("nasal_phantom")
>>> r = vfixtures.sweep(scene, {"k_d": [0.2]}, modes=["hands_on"], subjects=1,
...                     settings={"time_limit_s": 0.3}, workers=1, progress=False)
>>> r
SweepResult(1 cells: 1 ok, 0 failed; 1 trials; engine 'local')
>>> r.trials[["cell", "k_d", "mode", "subject", "end"]].values.tolist()
[[0, 0.2, 'hands_on', 0, 'timed_out']]
>>> r.cells[["k_d", "ok", "trials"]].values.tolist()
[[0.2, True, 1]]
"""

from __future__ import annotations

import difflib
import importlib
import itertools
import multiprocessing
import os
import signal
import socket
import time
import traceback
import warnings
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import (
    Any,
    Callable,
    Deque,
    Dict,
    Iterable,
    List,
    Mapping,
    Optional,
    Sequence,
    Tuple,
    Union,
)

import numpy as np
import pandas as pd

from .errors import SweepError
from .sim import MODES, TRIALS_COLUMNS, PathLike, run_experiment, setting_names

__all__ = ["SPECIAL_AXES", "SweepResult", "sweep"]

#: The grid axes that are not settings: ``subject`` (subject indices; the cell runs
#: ``only_subjects=[s]``) and ``seed`` (the experiment seed).
SPECIAL_AXES = ("subject", "seed")

#: Engines of :func:`sweep`.
ENGINES = ("local", "ray")

#: The summary columns of :attr:`SweepResult.cells` and :meth:`SweepResult.summary`.
SUMMARY_COLUMNS = (
    "trials",
    "completed",
    "timed_out",
    "faulted",
    "mean_error_tracker_mm",
    "mean_error_robot_mm",
    "mean_execution_time_s",
    "min_clearance_mm",
    "max_penetration_mm",
    "contacts",
)

#: Columns of :attr:`SweepResult.cells` after the grid's axes: the outcome, the trial
#: counts, the wall time, the rest of the summary, where the cell ran.
CELL_COLUMNS = (
    "ok",
    "error_type",
    "error",
    *SUMMARY_COLUMNS[:4],
    "wall_time_s",
    *SUMMARY_COLUMNS[4:],
    "worker",
    "traceback",
)

#: Trial columns whose names a grid axis would shadow: the axis's column in
#: :attr:`SweepResult.trials` is renamed (``seed`` is the trial's own seed there).
_TRIAL_COLUMN_OF_AXIS = {"seed": "experiment_seed"}

Cell = Dict[str, Any]


# --------------------------------------------------------------------------- result


@dataclass(repr=False)
class SweepResult:
    """The result of :func:`sweep`.

    ``trials``
        Every successful cell's trials (the columns of ``trials.csv``,
        :data:`vfixtures.TRIALS_COLUMNS`), preceded by ``cell`` (the cell's number) and
        one column per grid axis with the cell's value. The ``subject`` axis is the
        trials' own ``subject`` column; the ``seed`` axis is ``experiment_seed``
        (``seed`` is each trial's seed).
    ``cells``
        One row per cell, indexed by the cell's number: ``cell``, one column per grid
        axis, ``ok``, ``error_type`` and ``error`` (the exception's class name and
        message; ``WorkerDied`` when the worker process died), ``trials`` (rows in
        ``trials``), ``completed`` / ``timed_out`` / ``faulted`` (trials per end),
        ``wall_time_s`` (the worker's time for the cell), and summaries over the cell's
        trials: ``mean_error_tracker_mm``, ``mean_error_robot_mm`` (modes with a robot),
        ``mean_execution_time_s``, ``min_clearance_mm``, ``max_penetration_mm``,
        ``contacts`` (their sum); then ``worker`` (``host:pid``) and ``traceback``.
        Summaries are over every trial of the cell whatever its end (see
        :meth:`summary` to split them, e.g. by mode).
    ``grid``
        The grid as run: axis name -> list of values.
    ``settings``
        The settings every cell started from (a cell's axes override them).
    ``engine``, ``wall_time_s``
        The engine and the whole sweep's wall time.
    """

    trials: pd.DataFrame
    cells: pd.DataFrame
    grid: Dict[str, List[Any]]
    settings: Dict[str, Any] = field(default_factory=dict)
    engine: str = "local"
    wall_time_s: float = float("nan")

    @property
    def failures(self) -> pd.DataFrame:
        """The rows of :attr:`cells` whose cell failed (empty when all succeeded)."""
        return self.cells[~self.cells["ok"].astype(bool)]

    @property
    def ok(self) -> bool:
        """True when every cell succeeded."""
        return bool(self.cells["ok"].astype(bool).all())

    def raise_on_failure(self) -> SweepResult:
        """Raises :class:`vfixtures.SweepError` naming the failed cells (their
        parameters, error types and messages) if any cell failed; returns ``self``
        otherwise, so that ``sweep(...).raise_on_failure()`` chains."""
        f = self.failures
        if f.empty:
            return self
        lines = []
        for _, row in f.head(10).iterrows():
            params = ", ".join(f"{a}={row[a]!r}" for a in self.grid)
            lines.append(f"  cell {row['cell']} ({params}): {row['error_type']}: {row['error']}")
        more = f"\n  ... and {len(f) - 10} more" if len(f) > 10 else ""
        raise SweepError(
            f"{len(f)} of {len(self.cells)} sweep cells failed:\n" + "\n".join(lines) + more
        )

    def summary(self, by: Union[str, Sequence[str]] = "mode") -> pd.DataFrame:
        """The cells' summary columns split by trial columns (default: by mode): one
        row per cell and value of ``by``, with the cell's axes, ``trials``,
        ``completed`` / ``timed_out`` / ``faulted`` and the means, minimum and sums of
        :attr:`cells`. Failed cells have no row."""
        keys = [by] if isinstance(by, str) else list(by)
        unknown = [k for k in keys if k not in self.trials.columns]
        if unknown:
            raise SweepError(
                f"summary(by=...): {unknown} are not columns of the trials table "
                f"(columns: {', '.join(map(str, self.trials.columns))})"
            )
        axis_cols = [_trial_column(a) for a in self.grid]
        lead = ["cell", *dict.fromkeys(c for c in axis_cols if c not in keys), *keys]
        rows: List[Dict[str, Any]] = []
        if not self.trials.empty:
            for _, sub in self.trials.groupby(["cell", *keys], sort=True, dropna=False):
                first = sub.iloc[0]
                row = {c: first[c] for c in lead}
                row.update(_summarise(sub))
                rows.append(row)
        return pd.DataFrame(rows, columns=[*lead, *SUMMARY_COLUMNS])

    def __repr__(self) -> str:
        n = len(self.cells)
        bad = len(self.failures)
        return (
            f"SweepResult({n} cells: {n - bad} ok, {bad} failed; {len(self.trials)} trials; "
            f"engine {self.engine!r})"
        )


# --------------------------------------------------------------------------- workers


def _run_cell(spec: Cell) -> Cell:
    """Runs one cell in a worker process (local or Ray): never raises for a failure
    of the cell itself, returns it as ``ok=False`` with the error."""
    out: Cell = {"index": spec["index"], "worker": f"{socket.gethostname()}:{os.getpid()}"}
    t0 = time.perf_counter()
    try:
        e = run_experiment(
            spec["scenes"],
            subjects=spec["subjects"],
            trials=spec["trials"],
            modes=spec["modes"],
            seed=spec["seed"],
            settings=spec["settings"] or None,
            only_subjects=spec["only_subjects"],
            workers=1,
            progress=False,
        )
        out.update(ok=True, trials_frame=e.trials)
    except Exception as exc:  # noqa: BLE001 - every failure of a cell is reported
        out.update(
            ok=False,
            error_type=type(exc).__name__,
            error=str(exc),
            traceback=traceback.format_exc(),
        )
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _failure(spec: Cell, error_type: str, message: str, tb: Optional[str] = None) -> Cell:
    return {
        "index": spec["index"],
        "ok": False,
        "error_type": error_type,
        "error": message,
        "traceback": tb,
        "wall_time_s": float("nan"),
        "worker": None,
    }


def _exit_text(code: Optional[int]) -> str:
    if code is None:
        return "exit code unknown"
    if code < 0:
        try:
            return f"killed by signal {-code} ({signal.Signals(-code).name})"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _pool_processes(pool: ProcessPoolExecutor) -> List[Any]:
    # The executor's worker processes (a private attribute: used only to name a dead
    # worker's exit code and to stop workers promptly on Ctrl-C).
    procs = getattr(pool, "_processes", None)
    return list(procs.values()) if isinstance(procs, dict) else []


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    pool.shutdown(wait=False, cancel_futures=True)
    for p in _pool_processes(pool):
        try:
            p.terminate()
        except Exception:  # noqa: BLE001 - already gone
            pass


def _run_local(specs: Sequence[Cell], workers: int, report: Callable[[Cell], None]) -> None:
    """Runs the cells on a ProcessPoolExecutor (spawn). At most ``workers`` cells are
    in flight, so when a worker dies (the pool breaks) the suspects are exactly the
    cells in flight: they are re-run each alone in a fresh process, and a cell whose
    process dies again is reported as ``WorkerDied``; the other cells go on in a new
    pool."""
    ctx = multiprocessing.get_context("spawn")
    todo: Deque[Cell] = deque(specs)
    suspects: List[Cell] = []
    while todo:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx)
        running: Dict[Future[Cell], Cell] = {}
        broken = False
        try:
            while (todo and not broken) or running:
                while todo and not broken and len(running) < workers:
                    spec = todo.popleft()
                    try:
                        running[pool.submit(_run_cell, spec)] = spec
                    except BrokenProcessPool:
                        todo.appendleft(spec)
                        broken = True
                if not running:
                    break
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                if any(_is_broken(f) for f in done):
                    broken = True
                    # Every other cell in flight fails with the pool too (soon).
                    done, _ = wait(running)
                for f in done:
                    spec = running.pop(f)
                    exc = f.exception()
                    if exc is None:
                        report(f.result())
                    elif isinstance(exc, BrokenProcessPool):
                        suspects.append(spec)
                    else:  # e.g. a cell that cannot be pickled
                        report(_failure(spec, type(exc).__name__, str(exc)))
        except BaseException:
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True)
    for i in range(0, len(suspects), workers):
        _run_isolated(suspects[i : i + workers], ctx, report)


def _is_broken(f: Future[Cell]) -> bool:
    return isinstance(f.exception(), BrokenProcessPool)


def _isolated_cell(spec: Cell, conn: Any) -> None:
    """The target of an isolated cell's process: its result through the pipe."""
    try:
        conn.send(_run_cell(spec))
    finally:
        conn.close()


def _run_isolated(specs: Sequence[Cell], ctx: Any, report: Callable[[Cell], None]) -> None:
    """Runs each cell alone in a process of its own (concurrently), its result coming
    back through a pipe: a process that dies closes the pipe without a result, and its
    exit code is read from the process this function started and joined (a pool's
    worker may be reaped by the pool before its code can be read)."""
    started: List[Tuple[Cell, Any, Any]] = []
    try:
        for spec in specs:
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_isolated_cell, args=(spec, send), daemon=True)
            proc.start()
            send.close()
            started.append((spec, proc, recv))
        for spec, proc, recv in started:
            result: Optional[Cell] = None
            try:
                result = recv.recv()
            except EOFError:
                pass
            proc.join()
            if result is None:
                report(
                    _failure(
                        spec,
                        "WorkerDied",
                        f"the worker process died while running the cell "
                        f"({_exit_text(proc.exitcode)}), also when re-run alone in a "
                        f"fresh process",
                    )
                )
                continue
            warnings.warn(
                f"sweep: cell {spec['index']} was in flight when a worker process died; "
                f"re-run alone in a fresh process, it ran to its end",
                RuntimeWarning,
                stacklevel=4,
            )
            report(result)
    except BaseException:
        for _, proc, _ in started:
            if proc.is_alive():
                proc.terminate()
        raise


def _import_ray() -> Any:
    try:
        return importlib.import_module("ray")
    except ImportError as e:
        raise SweepError(
            "engine='ray' needs Ray, which is not installed: pip install vfixtures[ray]"
        ) from e


def _run_ray(
    specs: Sequence[Cell],
    workers: Optional[int],
    address: Optional[str],
    report: Callable[[Cell], None],
) -> None:
    """Runs the cells as Ray tasks (``num_cpus=1`` each), gathered with ``ray.wait``
    as they finish. Connects (``ray.init(address=address)``) only when Ray is not
    initialised yet, and then shuts down again at the end."""
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        kwargs: Dict[str, Any] = {"address": address}
        if workers is not None and address is None and not os.environ.get("RAY_ADDRESS"):
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=1)(_run_cell)
        limit = workers if workers is not None else len(specs)
        todo: Deque[Cell] = deque(specs)
        running: Dict[Any, Cell] = {}
        try:
            while todo or running:
                while todo and len(running) < limit:
                    spec = todo.popleft()
                    running[task.remote(spec)] = spec
                done, _ = ray.wait(list(running), num_returns=1)
                for ref in done:
                    spec = running.pop(ref)
                    try:
                        report(ray.get(ref))
                    except Exception as exc:  # noqa: BLE001 - a dead worker, a lost object
                        report(_failure(spec, type(exc).__name__, str(exc)))
        except BaseException:
            for ref in running:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - already finished
                    pass
            raise
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- tables


def _trial_column(axis: str) -> str:
    return _TRIAL_COLUMN_OF_AXIS.get(axis, axis)


def _summarise(t: pd.DataFrame) -> Dict[str, Any]:
    end = t["end"]
    return {
        "trials": int(len(t)),
        "completed": int((end == "completed").sum()),
        "timed_out": int((end == "timed_out").sum()),
        "faulted": int((end == "faulted").sum()),
        "mean_error_tracker_mm": float(t["avg_error_tracker_mm"].mean()),
        "mean_error_robot_mm": float(t["avg_error_robot_mm"].mean()),
        "mean_execution_time_s": float(t["execution_time_s"].mean()),
        "min_clearance_mm": float(t["min_clearance_mm"].min()),
        "max_penetration_mm": float(t["max_penetration_mm"].max()),
        "contacts": int(t["contacts"].sum()),
    }


def _constant_column(value: Any, n: int, index: pd.Index) -> pd.Series:
    if np.isscalar(value) or value is None:
        return pd.Series([value] * n, index=index)
    return pd.Series([value] * n, index=index, dtype=object)


def _tables(
    axes: Sequence[str], cells: Sequence[Cell], results: Sequence[Optional[Cell]]
) -> Tuple[pd.DataFrame, pd.DataFrame]:
    rows: List[Dict[str, Any]] = []
    frames: List[pd.DataFrame] = []
    empty = _summarise(pd.DataFrame({c: [] for c in TRIALS_COLUMNS}))
    for i, (params, res) in enumerate(zip(cells, results)):
        if res is None:  # cannot happen: every cell reports
            res = _failure({"index": i}, "SweepError", "the cell did not report")
        row: Dict[str, Any] = {"cell": i, **params}
        ok = bool(res.get("ok"))
        row.update(
            ok=ok,
            error_type=None if ok else res.get("error_type"),
            error=None if ok else res.get("error"),
        )
        t = res.get("trials_frame")
        if ok and isinstance(t, pd.DataFrame):
            row.update(_summarise(t))
            t = t.reset_index(drop=True)
            t.insert(0, "cell", i)
            pos = 1
            for a in axes:
                col = _trial_column(a)
                if col in t.columns:  # the subject axis: the trials' own column
                    continue
                t.insert(pos, col, _constant_column(params[a], len(t), t.index))
                pos += 1
            frames.append(t)
        else:
            row.update({k: (0 if isinstance(v, int) else float("nan")) for k, v in empty.items()})
        row.update(
            wall_time_s=res.get("wall_time_s", float("nan")),
            worker=res.get("worker"),
            traceback=res.get("traceback"),
        )
        rows.append(row)
    cells_df = pd.DataFrame(rows, columns=["cell", *axes, *CELL_COLUMNS])
    lead = ["cell", *dict.fromkeys(_trial_column(a) for a in axes if _trial_column(a) != "subject")]
    if frames:
        trials_df = pd.concat(frames, ignore_index=True)
    else:
        trials_df = pd.DataFrame(columns=[*lead, *TRIALS_COLUMNS])
    return trials_df, cells_df


# --------------------------------------------------------------------------- validation


def _as_int(value: Any) -> Optional[int]:
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    return None


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(type(a) is type(b) and a == b)
    except Exception:  # noqa: BLE001 - values without a truth value (arrays)
        return False


def _unknown_name(kind: str, name: Any, known: Sequence[str]) -> SweepError:
    close = difflib.get_close_matches(str(name), known, n=3)
    hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
    return SweepError(f"{kind}: unknown name {name!r}{hint}; valid names: {', '.join(known)}")


def _check_grid(
    grid: Mapping[str, Iterable[Any]], subjects: int, known: Sequence[str]
) -> Dict[str, List[Any]]:
    if not isinstance(grid, Mapping):
        raise SweepError(
            f"grid: expected a mapping of axis name -> list of values, got {type(grid).__name__}"
        )
    axes = [*SPECIAL_AXES, *known]
    out: Dict[str, List[Any]] = {}
    for name, values in grid.items():
        if not isinstance(name, str) or name not in axes:
            raise _unknown_name("grid", name, sorted(axes))
        if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Iterable):
            raise SweepError(
                f"grid[{name!r}]: expected a list of values, got {values!r} "
                f"(write [{values!r}] for a single value)"
            )
        vals = [_plain(v) for v in values]
        if not vals:
            raise SweepError(f"grid[{name!r}]: the list of values is empty")
        for i, v in enumerate(vals):
            if any(_same(v, w) for w in vals[:i]):
                raise SweepError(f"grid[{name!r}]: the value {v!r} is given twice")
        if name == "subject":
            for v in vals:
                s = _as_int(v)
                if s is None or not 0 <= s < subjects:
                    raise SweepError(
                        f"grid['subject']: {v!r} is not a subject index (0 .. {subjects - 1} "
                        f"with subjects={subjects})"
                    )
        if name == "seed":
            for v in vals:
                s = _as_int(v)
                if s is None or not 0 <= s < 2**64:
                    raise SweepError(f"grid['seed']: {v!r} is not a seed (an integer in [0, 2^64))")
        out[name] = vals
    return out


def _check_count(what: str, value: Any, minimum: int) -> int:
    v = _as_int(value)
    if v is None or v < minimum:
        raise SweepError(f"{what}: expected an integer >= {minimum}, got {value!r}")
    return v


def _scene_paths(scenes: Union[PathLike, Sequence[PathLike]]) -> List[str]:
    if isinstance(scenes, (str, os.PathLike)):
        scenes = [scenes]
    paths = [os.path.abspath(os.fspath(s)) for s in scenes]
    if not paths:
        raise SweepError("scenes: give at least one scene file")
    return paths


# --------------------------------------------------------------------------- sweep


def sweep(
    scenes: Union[PathLike, Sequence[PathLike]],
    grid: Mapping[str, Iterable[Any]],
    *,
    modes: Iterable[str] = ("hands_on", "teleop"),
    subjects: int = 10,
    trials: int = 1,
    seed: int = 2005,
    settings: Optional[Mapping[str, Any]] = None,
    engine: str = "local",
    workers: Optional[int] = None,
    address: Optional[str] = None,
    progress: bool = True,
) -> SweepResult:
    """Runs the simulated experiment on every cell of ``grid`` and gathers the trials.

    ``grid`` maps axis names (:func:`vfixtures.setting_names`, and the special axes
    ``subject`` and ``seed``) to lists of values; the sweep runs their Cartesian
    product. Each cell is one call of :func:`vfixtures.run_experiment` (``scenes``,
    ``subjects`` x ``trials`` x ``modes``, ``seed``; settings ``{**settings, **cell}``;
    ``only_subjects=[s]`` for a ``subject`` axis; one trial thread) in a worker
    process; with the same arguments a cell's trials are the same, bit for bit, as a
    direct call's. Scene paths are made absolute first, so workers with another
    working directory find them.

    ``engine="local"``: a :class:`concurrent.futures.ProcessPoolExecutor` with the
    ``spawn`` start method (the native module runs threads: never fork) and
    ``workers`` processes (default: the number of CPUs). Spawned workers import the
    caller's main module: a script must call :func:`sweep` under
    ``if __name__ == "__main__":``.
    ``engine="ray"``: one Ray task per cell (``num_cpus=1``); when Ray is not
    initialised yet, ``ray.init(address=address)`` connects to (or, with no address,
    starts) a cluster, with ``num_cpus=workers`` for a local one, and
    ``ray.shutdown()`` follows the sweep; ``workers`` then also caps the tasks in
    flight. ``progress=True`` shows a tqdm bar over cells.

    Failed cells (an exception in the cell: the class name and message are kept; a
    worker process that died: ``WorkerDied`` after one re-run alone, or Ray's
    ``WorkerCrashedError`` after one retry) are reported in the result's ``cells``
    and ``failures``, never raised; :meth:`SweepResult.raise_on_failure` raises them.

    Raises :class:`vfixtures.SweepError` before running anything for an unknown axis
    or setting name (the message lists the valid ones), an empty or non-list value
    list, a repeated value, a bad ``subject`` or ``seed`` value, an unknown mode or
    engine, bad counts, or ``engine="ray"`` without Ray installed.

    >>> import vfixtures
    >>> scene = vfixtures.bundled_scene("nasal_phantom")
    >>> vfixtures.sweep(scene, {"kd": [0.1]}, progress=False)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    vfixtures.errors.SweepError: grid: unknown name 'kd' (did you mean 'k_d', ...
    >>> r = vfixtures.sweep(scene, {"margin_m": [1.0]}, modes=["hands_on"], subjects=1,
    ...                     settings={"time_limit_s": 0.3}, workers=1, progress=False)
    >>> r.failures[["margin_m", "error_type"]].values.tolist()
    [[1.0, 'SceneError']]
    """
    t_start = time.perf_counter()
    known = setting_names()
    subjects = _check_count("subjects", subjects, 1)
    trials = _check_count("trials", trials, 1)
    seed_v = _as_int(seed)
    if seed_v is None or not 0 <= seed_v < 2**64:
        raise SweepError(f"seed: expected an integer in [0, 2^64), got {seed!r}")
    mode_list = [modes] if isinstance(modes, str) else list(modes)
    if not mode_list:
        raise SweepError(f"modes: give at least one of {', '.join(MODES)}")
    for m in mode_list:
        if m not in MODES:
            raise SweepError(f"modes: unknown mode {m!r}; valid modes: {', '.join(MODES)}")
    base = dict(settings or {})
    for name in base:
        if name not in known:
            raise _unknown_name("settings", name, known)
    axes = _check_grid(grid, subjects, known)
    if engine not in ENGINES:
        raise SweepError(f"engine: unknown engine {engine!r}; valid engines: {', '.join(ENGINES)}")
    if workers is not None:
        workers = _check_count("workers", workers, 1)
    if address is not None and engine != "ray":
        raise SweepError(f"address: only for engine='ray' (engine is {engine!r})")
    if engine == "ray":
        _import_ray()
    paths = _scene_paths(scenes)

    names = list(axes)
    cells: List[Dict[str, Any]] = [
        dict(zip(names, combo)) for combo in itertools.product(*(axes[a] for a in names))
    ]
    specs: List[Cell] = []
    for i, params in enumerate(cells):
        cell_settings = {k: v for k, v in params.items() if k not in SPECIAL_AXES}
        specs.append(
            {
                "index": i,
                "scenes": paths,
                "subjects": subjects,
                "trials": trials,
                "modes": mode_list,
                "seed": int(params.get("seed", seed_v)),
                "settings": {**base, **cell_settings},
                "only_subjects": [int(params["subject"])] if "subject" in params else None,
            }
        )

    from tqdm.auto import tqdm

    results: List[Optional[Cell]] = [None] * len(specs)
    failed = 0
    bar = tqdm(total=len(specs), desc="sweep", unit="cell", disable=not progress)

    def report(res: Cell) -> None:
        nonlocal failed
        results[int(res["index"])] = res
        if not res.get("ok"):
            failed += 1
            bar.set_postfix(failed=failed, refresh=False)
        bar.update(1)

    try:
        if engine == "local":
            n = workers if workers is not None else (os.cpu_count() or 1)
            _run_local(specs, max(1, min(n, len(specs))), report)
        else:
            _run_ray(specs, workers, address, report)
    finally:
        bar.close()

    trials_df, cells_df = _tables(names, cells, results)
    return SweepResult(
        trials=trials_df,
        cells=cells_df,
        grid=axes,
        settings=base,
        engine=engine,
        wall_time_s=time.perf_counter() - t_start,
    )
