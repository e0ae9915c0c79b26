"""Breakage checks on worker processes: the checks of one DEM step spread over the cores.

Each shape always goes to the same worker (by a hash of its vertices), so that worker's
BreakageModel keeps its operator and traction map; a worker sees the same sequence of checks of
a shape as a single model would, so the verdicts are the same. Workers run one BLAS and one numba
thread each: the cores are shared out by processes, not by threads. A worker that dies (killed, out
of memory) is started again, with an empty cache, and given its part of the round once more.
"""
from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import pickle
import signal
import threading
import weakref
import zlib
from collections.abc import Iterable, Sequence

from numpy.typing import ArrayLike

from granbreak.contacts import check_tolerance
from granbreak.items import as_item, check_on_error, with_index
from granbreak.model import CACHE_BYTES, CONFIRMED_CACHE, REFINED_CACHE, BreakageModel
from granbreak.records import Contact, Material, Verdict
from granbreak.shapes import shape_key

log = logging.getLogger("granbreak")


def default_workers() -> int:
    """Worker processes when none are asked for: one per core, at most 8 (1 on a single core)."""
    return max(1, min(8, os.cpu_count() or 1))


def physical_memory() -> int | None:
    """Bytes of memory of this machine, None where the system does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def worker_cache_bytes(workers: int, memory: int | None) -> int:
    """Each worker's shape-cache budget when none is asked for: the model's default (CACHE_BYTES), at
    most the worker's share of half the memory. A model holds up to 1 + REFINED_CACHE +
    CONFIRMED_CACHE times its budget (its shapes, the refined and the confirmed ones), so 8 workers
    on 16 GiB get 585 MiB each, and their caches 8 GiB in all."""
    if not memory:
        return CACHE_BYTES
    return max(64 << 20, min(CACHE_BYTES, int(memory / (2 * (1 + REFINED_CACHE + CONFIRMED_CACHE) * workers))))


class CheckPool:
    """BreakageModel.check / check_many run by `workers` processes, each holding its own model.

    material and model_kwargs are those of gb.BreakageModel; without cache_bytes each worker's model
    gets `worker_cache_bytes` (all of them together hold at most half the memory; `self.cache_bytes`).
    Use as a context manager or call close(); the workers also end with the interpreter. Workers are
    spawned, so a script that makes a pool needs the usual `if __name__ == "__main__":` guard around
    its work.
    """

    def __init__(self, material: Material, workers: int | None = None, **model_kwargs):
        BreakageModel(material, **model_kwargs)              # bad arguments fail here, not in a worker
        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers!r}.")
        if "cache_bytes" not in model_kwargs:
            model_kwargs = {**model_kwargs, "cache_bytes": worker_cache_bytes(self.workers, physical_memory())}
        self.cache_bytes = int(model_kwargs["cache_bytes"])
        self._start = (material, model_kwargs)
        self._conns, self._procs = [None] * self.workers, [None] * self.workers
        self._round = 0                                      # each batch's answers carry its round
        with _sigint_held():                                 # inherited: Ctrl-C is the parent's
            for w in range(self.workers):
                self._spawn(w)
            self._finalizer = weakref.finalize(self, _shutdown, self._conns, self._procs)
        self.errors: list[tuple[int, Exception]] = []      # (item index, error) of the last check_many
        self._first = None

    def _spawn(self, w: int):
        """Start worker w (again: the lists the finalizer holds are updated in place)."""
        ctx = multiprocessing.get_context("spawn")           # safe with threads (BLAS, numba) in the parent
        parent, child = ctx.Pipe()
        p = ctx.Process(target=_serve, args=(child, *self._start), daemon=True)
        p.start()
        child.close()
        self._conns[w], self._procs[w] = parent, p

    def _restart(self, w: int, part):
        """Worker w died (its pipe broke): start it again and send it its part of the round once more."""
        code = self._procs[w].exitcode
        log.warning("granbreak check worker %d died (exit code %s%s); starting it again", w, code,
                    ": killed, out of memory?" if code == -signal.SIGKILL else "")
        self._conns[w].close()
        with _sigint_held():
            self._spawn(w)
        self._conns[w].send((self._round, part))

    def _exchange(self, parts) -> list:
        """Each worker's part of a round sent, and its answers for this round received. A worker that
        died is started again once for the round; answers of an earlier round (left in a pipe when a
        round was cut short) are dropped, so that no verdict goes to another grain."""
        self._round += 1
        retried = set()
        for w, part in enumerate(parts):
            if part:
                try:
                    self._conns[w].send((self._round, part))
                except OSError:                      # BrokenPipeError, ConnectionResetError
                    retried.add(w)
                    self._restart(w, part)
        answers = []
        for w, part in enumerate(parts):
            while part:
                try:
                    got, batch = self._conns[w].recv()
                except (EOFError, OSError):
                    if w in retried:
                        raise RuntimeError(f"granbreak check worker {w} died twice on the same grains (exit code "
                                           f"{self._procs[w].exitcode}; out of memory?).") from None
                    retried.add(w)
                    self._restart(w, part)
                    continue
                if got == self._round:
                    answers.extend(batch)
                    break
        return answers

    def check(self, vertices: ArrayLike, contacts: Iterable[Contact], eps: float | None = None,
              pose: tuple[ArrayLike, float] | None = None, tolerance: float | None = None) -> Verdict:
        """BreakageModel.check on a worker (its error raised as such)."""
        try:
            return self.check_many([(vertices, contacts, eps, pose)], tolerance=tolerance)[0]
        except Exception:                                  # the worker's error itself, without "item 0: "
            if self._first is None:
                raise
            raise self._first from None

    def check_many(self, items: Sequence[tuple], on_error: str = "raise",
                   tolerance: float | None = None) -> list[Verdict | None]:
        """Verdicts for a list of (vertices, contacts[, eps[, pose]]), in order, as BreakageModel.check_many:
        on_error="raise" raises the first failing item's error ("item k: ..."), "skip" gives None for it
        and keeps (index, error) in `self.errors` (and logs it); tolerance: as in BreakageModel.check."""
        check_on_error(on_error)
        if tolerance is not None:
            check_tolerance(tolerance)
        items = list(items)
        self.errors, self._first = [], None
        parts = [[] for _ in self._conns]
        for k, item in enumerate(items):
            try:
                item = as_item(item, k)
            except TypeError as e:
                if on_error == "raise":
                    raise with_index(e, k) from None
                self.errors.append((k, with_index(e, k)))
                continue
            item = tuple(item) + (None,) * (4 - len(item)) + (tolerance,)
            parts[_worker_of(item[0], self.workers)].append((k, item))
        out, error = [None] * len(items), None
        for k, ok, value in self._exchange(parts):
            if ok:
                out[k] = value
            else:
                self.errors.append((k, with_index(value, k)))
                if error is None or k < error[0]:
                    error = (k, value)
        self.errors.sort(key=lambda e: e[0])
        if error is not None and on_error == "raise":
            self._first = error[1]
            raise with_index(error[1], error[0])
        for k, err in self.errors:
            log.warning("breakage check skipped: %s: %s", type(err).__name__, err)
        return out

    def close(self):
        self._finalizer()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


@contextlib.contextmanager
def _sigint_held():
    """SIGINT and SIGTERM held while workers start. The main thread blocks them, and a spawned worker
    inherits that mask, so a Ctrl-C at the terminal (sent to the whole process group) reaches only
    the parent, which closes the pool, instead of printing a KeyboardInterrupt from every worker
    still importing numba. A signal the parent receives meanwhile (another thread may take it) is
    only noted, so that no worker is left half-started (it prints an EOFError from spawn_main: a
    SIGTERM while the workers started did, on a loaded machine), and delivered once the workers
    are up: SIGINT as KeyboardInterrupt, SIGTERM to the handler that was in place."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    held = (signal.SIGINT, signal.SIGTERM)
    seen = []
    previous = {s: signal.signal(s, lambda n, f: seen.append(n)) for s in held}
    previous_mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(held))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous_mask)   # a pending signal lands in `seen`
        for s in held:
            signal.signal(s, signal.SIG_DFL if previous[s] is None else previous[s])
    if signal.SIGTERM in seen:
        signal.raise_signal(signal.SIGTERM)
    if signal.SIGINT in seen:
        raise KeyboardInterrupt


def _worker_of(vertices, workers: int) -> int:
    key = shape_key(vertices)
    return zlib.crc32(key) % workers if key is not None else 0


def _serve(conn, material, model_kwargs):
    """Worker loop: (round, [(index, (vertices, contacts, eps, pose, tolerance)), ...]) in,
    (round, [(index, ok, verdict or error), ...]) out."""
    import numba
    from threadpoolctl import threadpool_limits

    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the parent's: it closes the pool
    threadpool_limits(1)
    numba.set_num_threads(1)
    model = BreakageModel(material, **model_kwargs)
    _warm_up(material, model_kwargs)
    while True:
        try:
            batch = conn.recv()
        except EOFError:
            return
        if batch is None:
            return
        round_, batch = batch
        answers = []
        for k, item in batch:
            try:
                answers.append((k, True, model.check(*item)))
            except Exception as e:                     # noqa: BLE001 — handed back to the caller
                answers.append((k, False, _picklable(e)))
        conn.send((round_, answers))


def _warm_up(material, model_kwargs):
    """One breaking check on a throwaway model: loads every compiled kernel before the first batch."""
    from granbreak.geometry import disc_polygon
    from granbreak.records import Contact

    v = disc_polygon(1.0, 8)
    contacts = [Contact(v[0], -v[0]), Contact(v[4], -v[4])]
    warm = BreakageModel(material, **model_kwargs)
    for _ in range(2):                                 # the first check builds the shape's maps
        try:
            warm.check(v, contacts, eps=1e-9)
        except Exception:                              # noqa: BLE001 — only a warm-up
            return


def _picklable(e: Exception) -> Exception:
    try:
        pickle.dumps(e)
        return e
    except Exception:                                  # noqa: BLE001
        return RuntimeError(f"{type(e).__name__}: {e}")


def _shutdown(conns, procs):
    for conn in conns:
        try:
            conn.send(None)
        except (OSError, BrokenPipeError):
            pass
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.terminate()
    for conn in conns:
        conn.close()
