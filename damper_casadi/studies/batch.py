"""Many fits at once: problem recipes (pure data), and serial, local-process and Dask backends.

CasADi objects are never pickled across processes: a :class:`ProblemRecipe` says how to build
a :class:`~damper_casadi.fit.problem.FitProblem` (problem file, lap, parameter and road
overrides, start values), and each worker builds it itself (models are derived once per
worker process; compiled RK4 steps come from the shared build cache).

A task that raises gives a row with ``status = "error"`` and the reason; a worker process that
dies fails its task (``status = "worker_died"``), and the caller records what finished so a
re-run can resume.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from damper_casadi.errors import DamperCasadiError

BACKENDS = ("serial", "processes", "dask")


@dataclass(frozen=True)
class ProblemRecipe:
    """How to build a fit problem; picklable, so a worker can rebuild it.

    Parameters
    ----------
    problem : str
        Bundled problem name or a path to a problem TOML.
    lap_file : str, optional
        A lap CSV replacing the problem's lap.
    quick : bool
        The short lap (1 s), as ``run --quick``.
    duration : float, optional
        Cut the lap to its first ``duration`` seconds.
    fixed : tuple of (name, value)
        Model parameters [SI] replacing the set's (a car variant).
    road : tuple of (key, value)
        Overrides of the problem's ``[road]`` table (``class``, ``seed``, ...).
    starts : tuple of (name, value)
        Start values [SI] of free parameters (clipped into the bounds).
    compiled : bool or None
        The FitProblem's ``compiled`` option.
    objective : tuple of term descriptions
        Replace the problem's objective: each term as a sorted tuple of ``(key, value)``
        pairs of a problem file's term table (``kind``, ``weight``, options).
    term_bounds : tuple of (term description, lower, upper)
        Terms held within bounds (epsilon constraints).
    overrides : tuple of (name, value)
        The command line's ``--set`` values [SI] (fixed parameters, recorded in the result's
        provenance).
    max_iter : int, optional
        Ipopt's iteration cap in place of the problem's.
    report : bool
        ``False``: the fit's result is its optimum only (``FitProblem.report``: a multi-start's
        window solves).
    polish : bool, optional
        The problem's ``polish`` in place of its own.
    dt : str, optional
        The step in place of the problem file's (``"auto"`` or a time with its unit, as ``--dt``).
    step_checks : frozenset
        The digests of the step checks the process that made the recipe passed
        (``fit.problem.passed_step_checks``, set by a multi-start): a worker that builds it takes
        them as passed instead of checking again. Not part of the recipe's identity.
    """

    problem: str
    lap_file: str | None = None
    quick: bool = False
    duration: float | None = None
    fixed: tuple = ()
    road: tuple = ()
    starts: tuple = ()
    compiled: bool | None = None
    objective: tuple = ()
    term_bounds: tuple = ()
    ipopt_options: tuple = ()
    overrides: tuple = ()
    max_iter: int | None = None
    polish: bool | None = None
    dt: str | None = None
    report: bool = True
    base: Any = field(default=None, compare=False, repr=False)  # frozen(): the problem file's FitSpec, read once
    step_checks: frozenset = field(default=frozenset(), compare=False, repr=False)

    def frozen(self) -> "ProblemRecipe":
        """The recipe with its problem file read once.

        The recipe with the problem file read once, here (its spec, with the overrides, step,
        lap and the digests of every input file): the workers it goes to build from that spec and
        never read the file again, so an edit during a study changes none of its fits."""
        if self.base is not None:
            return self
        from damper_casadi.fit.spec import with_digests

        return dataclasses.replace(self, base=with_digests(self._file_spec().with_lap(self.lap_file)))

    def _file_spec(self):
        from damper_casadi.fit.problem_file import load_problem_spec, with_overrides, with_step

        return with_step(with_overrides(load_problem_spec(self.problem), dict(self.overrides)), self.dt)

    def spec(self) -> Any:
        """The fit spec this recipe describes.

        The :class:`~damper_casadi.fit.spec.FitSpec` this recipe describes: the problem
        file's (as :meth:`frozen` read it, else as it reads now), with the recipe's step, values,
        road, lap, objective and solver settings."""
        from damper_casadi.fit.objectives import Objective, term_from_dict

        spec = self.base if self.base is not None else self._file_spec()
        change: dict = {}
        if self.road:
            change["road"] = {**spec.road, **dict(self.road)}
        if self.duration is not None:
            change["duration"] = float(self.duration) if spec.duration is None else min(spec.duration,
                                                                                         float(self.duration))
        if self.objective:
            change["objective"] = Objective(tuple(term_from_dict(dict(t)) for t in self.objective))
        if self.ipopt_options:
            change["ipopt_options"] = tuple(self.ipopt_options)
        if self.max_iter is not None:
            change["max_iter"] = int(self.max_iter)
        if self.polish is not None:
            change["polish"] = bool(self.polish)
        if self.quick:
            change["quick"] = True
        spec = dataclasses.replace(spec, **change) if change else spec
        return spec.with_lap(self.lap_file).with_starts(dict(self.starts)).with_fixed(dict(self.fixed))

    def build(self):
        """The FitProblem this recipe describes.

        The :class:`~damper_casadi.fit.problem.FitProblem` this recipe describes, built in
        the calling process (a worker's); nothing is simulated until it is solved."""
        from damper_casadi.fit.problem import trust_step_checks
        from damper_casadi.fit.problem_file import build_problem

        self._check_inputs_unchanged()
        trust_step_checks(self.step_checks)
        prob = build_problem(self.spec(), lap_file=self.lap_file, compiled=self.compiled, fixed_extra=dict(self.fixed))
        if self.term_bounds:
            from damper_casadi.fit.objectives import term_from_dict

            bounds = tuple((term_from_dict(dict(t)), lo, hi) for t, lo, hi in self.term_bounds)
            prob = dataclasses.replace(prob, objective_terms=prob.objective_terms, objective_output=None,
                                       term_bounds=bounds)
        if not self.report:
            prob = dataclasses.replace(prob, report=False)
        return prob

    def _check_inputs_unchanged(self) -> None:
        """A frozen recipe's input files (the model file, the parameter files, the lap CSV, the
        tyre files) as :meth:`frozen` read them: a worker reads them again by path, so a file
        edited or removed during a study would give its later fits another car or lap.

        Raises
        ------
        ParameterError
            Naming the file, and that the study read it at its start."""
        if self.base is None or not self.base.digests:
            return
        from pathlib import Path

        from damper_casadi.errors import ParameterError
        from damper_casadi.fit.spec import input_state

        own = Path(self.base.path).resolve() if self.base.path else None
        for file, digest in self.base.digests:
            if own is not None and Path(file) == own:
                continue  # the problem file itself: the frozen spec holds what it said
            state = input_state(file, digest)
            if state != "same":
                raise ParameterError(f"problem '{self.problem}': its input file '{file}' "
                                     f"{'is gone' if state == 'gone' else 'has changed'} since this study "
                                     f"read it at its start (its fits so far used the file as it was then): restore it, "
                                     f"or start the study again to use the file as it is now")

    def with_starts(self, starts: dict) -> "ProblemRecipe":
        """The same recipe with the free parameters started at ``starts``.

        Parameters
        ----------
        starts : dict
            Free parameter name -> start value [SI].
        """
        return dataclasses.replace(self, starts=tuple(sorted(starts.items())))


@dataclass(frozen=True)
class Task:
    """One fit to run: a key the caller chooses, the recipe, and data echoed into the row."""

    key: str
    recipe: ProblemRecipe
    echo: tuple = ()


def solve_task(task: Task) -> dict:
    """Build and solve one task; always returns a row (never raises for a bad point)."""
    return _row_of(task.key, task.recipe, dict(task.echo))


def objective_label(label: str = "||dW||", unit: str = "N") -> str:
    """``||dW|| [N]``: how a row's objective is shown."""
    return label + (f" [{unit}]" if unit else "")


def row_objective(row: dict, digits: int = 6) -> str:
    """``||dW|| = 1234.5 N`` of a row (the thesis's objective when the row does not say); a row
    that ended in an error says it instead (``no ||dW||: <the error>``), so that a progress line
    tells why."""
    label = row.get("objective_label") or objective_label()
    name, _, unit = label.rpartition(" [") if label.endswith("]") else (label, "", "")
    if row.get("error") and not math.isfinite(row.get("objective", math.nan)):
        return f"no {name}: {row['error']}"
    return f"{name} = {row['objective']:.{digits}g}" + (f" {unit[:-1]}" if unit else "")


def _failure(status: str, reason: str) -> dict:
    """The fields of a row that has no result."""
    return {"success": False, "status": status, "objective": float("nan"), "params": {}, "initial_params": {},
            "iterations": 0, "error": reason}


def _timed_row(key: str, echo: dict, work: Callable[[], dict]) -> dict:
    """``{"key", **echo, **work()}`` with the wall time and worker; an error becomes a failed row."""
    t0 = time.perf_counter()
    row = {"key": key, **echo}
    try:
        row.update(work())
    except DamperCasadiError as e:
        row.update(_failure("error", str(e).replace("\n", " ")))
    except Exception as e:  # a bug or a solver crash: keep the sweep going, record why
        row.update(_failure("error", traceback.format_exception_only(type(e), e)[-1].strip()))
    row["wall_s"] = time.perf_counter() - t0
    row["worker_pid"] = os.getpid()
    return row


def _row_of(key: str, problem_or_recipe, echo: dict | None = None) -> dict:
    def work():
        if isinstance(problem_or_recipe, ProblemRecipe):
            prob = problem_or_recipe.build()
            if prob.report is True:  # the row keeps the optimum's values: its start is not simulated
                from damper_casadi.fit.problem import REPORT_CHECKED

                prob = dataclasses.replace(prob, report=REPORT_CHECKED)
        else:
            prob = problem_or_recipe
        res = prob.solve()
        return {"success": bool(res.success), "status": res.status, "objective": float(res.objective),
                "objective_label": objective_label(res.objective_output, res.objective_unit),
                "objective_sense": int(res.objective_sense),
                "terms": {k: float(v) for k, v in res.terms.items()},
                "params": {k: float(v) for k, v in res.params.items()},
                "initial_params": {k: float(v) for k, v in res.initial_params.items()},
                "iterations": int(res.iterations), "error": ""}

    return _timed_row(key, echo or {}, work)


def _failed_row(task, status: str, reason: str) -> dict:
    return {"key": task.key, **dict(getattr(task, "echo", ())), **_failure(status, reason), "wall_s": float("nan"),
            "worker_pid": None}


#: a batch on worker processes says how far it is at least this often [s] (``heartbeat``)
HEARTBEAT_S = 10.0
#: ... and looks for Ctrl-C at least this often [s]
WAIT_S = 0.5


def run_tasks(tasks: Iterable, backend: str = "processes", workers: int | None = None,
              dask_address: str | None = None, on_row: Callable[[dict], None] | None = None,
              fn: Callable = solve_task, heartbeat: Callable[[str], None] | None = None,
              what: str = "fit") -> list[dict]:
    """Solve every task with ``fn`` (:func:`solve_task` by default, or
    :func:`damper_casadi.studies.multistart.solve_multistart_task`); rows in task order. ``on_row`` is called as each row finishes.

    ``backend``: ``serial`` (in this process), ``processes`` (local processes, all cores by
    default), ``dask`` (a local cluster when ``dask_address`` is ``"local"`` or None, else the
    scheduler at that address, e.g. ``tcp://host:8786``). ``heartbeat`` (processes): a line
    every :data:`HEARTBEAT_S` seconds while tasks run (done, running, the time so far and an
    estimate of what is left at the rate so far). ``what`` names a task in the messages
    (``"fit"``, ``"candidate screen"``).
    """
    tasks = list(tasks)
    if backend not in BACKENDS:
        raise DamperCasadiError(f"backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise DamperCasadiError("task keys must be unique")
    done: dict[str, dict] = {}

    def finish(row):
        done[row["key"]] = row
        if on_row is not None:
            on_row(row)

    if not tasks:
        return []
    if backend == "serial":
        from damper_casadi import interrupt

        for t in tasks:
            finish(fn(t))
            interrupt.check("the batch")
    elif backend == "processes":
        _run_processes(tasks, workers, finish, fn, done, heartbeat, what)
    else:
        _run_dask(tasks, workers, dask_address, finish, fn)
    return [done[k] for k in keys]


def _quietly(fn, task):
    """``fn(task)`` in a worker, with the plausibility warnings off: the parent process loaded
    the same parameter set and has said them once (a worker would print each in full, once per
    worker)."""
    import warnings

    from damper_casadi.plausibility import PlausibilityWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlausibilityWarning)
        return fn(task)


def progress_line(n_done: int, total: int, running: list[str], elapsed: float) -> str:
    """``3 of 8 done after 1 min 5 s; running: a, b; about 2 min 10 s left at the rate so far``."""
    left = total - n_done
    eta = f"about {_duration(elapsed / n_done * left)} left at the rate so far" if n_done else "no estimate before the first"
    run = f"; running: {', '.join(running)}" if running else ""
    return f"{n_done} of {total} done after {_duration(elapsed)}{run}; {eta}"


def _duration(s: float) -> str:
    s = max(float(s), 0.0)
    return f"{s:.0f} s" if s < 60 else f"{int(s // 60)} min {s % 60:.0f} s"


#: the pools of the open :func:`shared_pool` contexts (innermost last): ``{"ex", "n"}``
_SHARED: list = []


@contextlib.contextmanager
def shared_pool():
    """Inside, the ``processes`` batches of :func:`run_tasks` share one pool of workers.

    It is started by the first such batch (other backends never start one) and ended at the exit, so a study of several batches in
    turn (a multi-start's screen, then its whole-lap solves) starts its workers, their imports
    and their model builds once: each costs a few seconds a worker."""
    holder: dict = {"ex": None, "n": 0}
    _SHARED.append(holder)
    try:
        yield
    finally:
        _SHARED.remove(holder)
        if holder["ex"] is not None:
            holder["ex"].shutdown(wait=True)


def _pool(n: int, shared):
    """A spawn pool of ``n`` workers, or the open shared pool (started, or restarted at another
    size, here)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from damper_casadi import interrupt

    if shared is not None and shared["ex"] is not None and shared["n"] == n:
        return shared["ex"]
    if shared is not None and shared["ex"] is not None:
        shared["ex"].shutdown(wait=True)
    # spawn: a fresh interpreter per worker (CasADi and threads do not survive fork safely); the
    # workers ignore SIGINT: on Ctrl-C this process cancels what has not started and ends them
    ex = cf.ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"),
                                initializer=interrupt.ignore_in_worker)
    if shared is not None:
        shared.update(ex=ex, n=n)
    return ex


def _run_processes(tasks, workers, finish, fn, done, heartbeat=None, what: str = "fit") -> None:
    import concurrent.futures as cf
    import time

    from damper_casadi import interrupt

    shared = _SHARED[-1] if _SHARED else None
    n = workers or os.cpu_count() or 1
    if shared is None:
        n = min(n, len(tasks))
    ex = _pool(n, shared)
    try:
        # the workers start at the first submission, reading these, and ignoring SIGINT from their start
        with _one_blas_thread(), interrupt.children_ignore_sigint():
            futs = {ex.submit(_quietly, fn, t): t for t in tasks}
        pending, t0 = set(futs), time.monotonic()
        last = t0
        with interrupt.deferred():  # Ctrl-C acts after a wait of at most WAIT_S, never inside one
            while pending:
                ready, pending = cf.wait(pending, timeout=WAIT_S, return_when=cf.FIRST_COMPLETED)
                for f in ready:
                    t = futs[f]
                    try:
                        finish(f.result())
                    except cf.process.BrokenProcessPool as e:
                        if shared is not None:
                            shared["ex"] = None  # broken for good: the next batch starts its own
                        finish(_failed_row(t, "worker_died", f"a worker process died ({e}); re-run with --resume"))
                    except Exception as e:
                        finish(_failed_row(t, "error", f"{type(e).__name__}: {e}"))
                    last = time.monotonic()  # a row's own line just said how far it is
                interrupt.check("the batch")
                now = time.monotonic()
                if heartbeat is not None and pending and now - last >= HEARTBEAT_S:
                    # the pool queues one call past its workers (marked running too): the first n are
                    running = [_label(futs[f]) for f in futs if f in pending and f.running()][:n]
                    heartbeat(progress_line(len(tasks) - len(pending), len(tasks), running, now - t0))
                    last = now
    except KeyboardInterrupt:
        interrupt.request()
        _end_pool(ex)
        if shared is not None:
            shared["ex"] = None
        raise interrupt.Interrupted(f"interrupted after {len(done)} of {len(tasks)} {what}(s): the workers were "
                                    f"stopped") from None
    if shared is None or ex is not shared["ex"]:  # its own, or a shared pool a dead worker broke
        ex.shutdown(wait=True)


#: the thread-count variables of the BLAS libraries NumPy and SciPy may be built with
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _one_blas_thread():
    """One BLAS thread in the worker processes started inside (where the user has not chosen):
    a worker per core each with a BLAS pool of a thread per core oversubscribes the cores, and
    the small matrices of a screen or a fit then spend their time in the pools' spinning (a
    2-2-2 strut screen on two workers ran 2.5 times slower), and one thread of a compiled sweep
    (``transcription.SWEEP_THREADS_ENV``: a Gauss-Newton fit's tangent sweep beside its forward
    sweep, an exact Hessian's directions)."""
    from damper_casadi.fit.transcription import SWEEP_THREADS_ENV

    saved = {k: os.environ.get(k) for k in (*BLAS_THREAD_VARIABLES, SWEEP_THREADS_ENV)}
    for k, v in saved.items():
        if v is None:
            os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


def _label(task) -> str:
    """How a progress line names a task: its label, else its key."""
    return str(getattr(task, "label", None) or getattr(task, "key", "?"))


def _end_pool(ex) -> None:
    """Cancel a process pool's queued work and end its workers now (Ctrl-C)."""
    procs = list(getattr(ex, "_processes", {}).values())
    manager = getattr(ex, "_executor_manager_thread", None)   # (shutdown() drops the reference)
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(5)
        if p.is_alive():
            p.kill()
    # the pool's manager thread closes its wake-up pipe as it ends; at exit concurrent.futures
    # wakes it through that pipe, and a close between its check and its write printed
    # "OSError: Bad file descriptor" after the interrupted line (1 Ctrl-C in 10): ended here first.
    # The thread is taken before shutdown(), which sets the pool's reference to it to None (so an
    # earlier version of this join never ran, and the race stayed)
    if manager is not None:
        manager.join(5)


def _run_dask(tasks, workers, address, finish, fn) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise DamperCasadiError("the Dask backend needs dask.distributed: pip install 'damper-casadi[dask]'") from None
    cluster = None
    if address in (None, "local"):
        n = min(workers or os.cpu_count() or 1, len(tasks))
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=40)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=10)
        except (OSError, TimeoutError) as e:
            raise DamperCasadiError(f"cannot reach the Dask scheduler at {address}: {e}") from None
    try:
        futs = {client.submit(_quietly, fn, t, key=f"damper-casadi-{t.key}-{os.getpid()}-{time.time_ns()}", pure=False): t
                for t in tasks}
        from damper_casadi import interrupt

        try:
            for f in as_completed(list(futs)):
                t = futs[f]
                try:
                    finish(f.result())
                except Exception as e:  # KilledWorker after Dask's retries, or a lost connection
                    status = "worker_died" if type(e).__name__ == "KilledWorker" else "error"
                    finish(_failed_row(t, status, f"{type(e).__name__}: {e}"))
                interrupt.check("the batch")
        except KeyboardInterrupt:
            interrupt.request()
            client.cancel(list(futs))
            raise interrupt.Interrupted("interrupted: the Dask tasks were cancelled") from None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
