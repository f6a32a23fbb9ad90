"""Tiles on a Dask cluster: the command line's `--cluster tcp://HOST:8786` / `--workers N`.

The Blender process exports the frame and prepares it (lights, VPLs, forest: pipeline.prepare),
as for a local render; only the tiles leave it. The prepared Frame is scattered to every worker
once per frame (its Embree scene is not pickled: each worker process builds its own on the first
tile), `pipeline.render_tile` runs there per tile, the results come back in any order and the
Assembly places them: render_tile is pure, so the pixels are the local render's, byte for byte.

Workers need no Blender, only the core (NumPy, embreex, numba + llvmlite) and this package on
their Python path: `import lightcuts_engine.core...` runs lightcuts_engine/__init__.py, which
imports bpy only inside register(). Before the render the workers are asked what they run
(`worker_facts`): a different Python, NumPy, embreex or numba, or other lightcuts_engine core
sources than this process would make other pixels, so it is refused in one line.

A worker lost mid-render: the scheduler re-runs the tiles it was computing on the others (every
worker holds the frame, so it is not lost with one of them); `retries` re-runs a tile whose task
raised. Dask stays an optional dependency of the command line: nothing imports it unless a
cluster was asked for, and it is never part of the extension.

bpy-free.
"""

from __future__ import annotations

import hashlib
import logging
import os
import queue
import re
import sys
import uuid
from pathlib import Path

# Re-runs of a tile whose task raised on a worker (a lost worker's tiles are re-run by the
# scheduler itself, up to its `distributed.scheduler.allowed-failures`, 3 by default).
RETRIES = 2
# Seconds to reach the scheduler, and to wait for its first worker.
CONNECT_TIMEOUT = float(os.environ.get("LIGHTCUTS_CLUSTER_TIMEOUT", "10") or 10)
MAX_WORKERS = 256
# How often a waiting render looks at should_stop() (Esc, Ctrl-C is an exception anyway).
POLL_SECONDS = 0.25
SCHEMES = ("tcp", "tls")
# Blender's frame range (MINAFRAME .. MAXFRAME) and how many frames one run takes.
MIN_FRAME, MAX_FRAME = -1048574, 1048574
MAX_FRAMES = 100_000

PACKAGE_ROOT = Path(__file__).resolve().parent


class ClusterError(ValueError):
    """A cluster that cannot be used (missing package, bad address, unreachable, mismatched
    workers): one line, exit 2. A ValueError, so the engine reports it as the user's to fix."""


# --- arguments -------------------------------------------------------------------------------


def require_dask():
    """The distributed module, or a one-line ClusterError naming the missing package."""
    try:
        import distributed
    except ImportError as e:
        name = getattr(e, "name", None) or "distributed"
        raise ClusterError(
            f"--cluster/--workers need the Python package '{name.split('.')[0]}'"
            " (pip install dask distributed); it is not installed"
        ) from None
    # The command line speaks for itself in one line; Dask's own log lines (a worker restarted,
    # a connection retried) would interleave with its progress bar.
    # (Dask's logging config gives several of its loggers their own level: quiet them all.)
    for name in ["distributed", *logging.root.manager.loggerDict]:
        if name == "distributed" or name.startswith("distributed."):
            logging.getLogger(name).setLevel(logging.CRITICAL)
    return distributed


def check_address(text: str) -> str:
    """tcp://HOST:PORT (or tls://; a bare HOST:PORT means tcp://), as a scheduler address."""
    raw = text.strip()
    scheme, sep, rest = raw.partition("://")
    if not sep:
        scheme, rest = "tcp", raw
    m = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):([0-9]{1,5})", rest)
    if scheme.lower() not in SCHEMES or m is None or not (0 < int(m.group(2)) < 65536):
        raise ClusterError(
            f"--cluster {text}: expected a scheduler address tcp://HOST:PORT "
            "(e.g. tcp://farm-head:8786)"
        )
    return f"{scheme.lower()}://{m.group(1)}:{int(m.group(2))}"


def check_workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not (1 <= n <= MAX_WORKERS):
        raise ClusterError(
            f"--workers {text}: expected a number of processes from 1 to {MAX_WORKERS}"
        )
    return n


def parse_frames(text: str) -> list[int]:
    """`A-B` (inclusive), `N`, or a comma-separated list of those (`1-10,20,30-32`), in the
    order given; each frame once. Negative frames are written `-5`, a range `-5--1`."""
    frames, seen = [], set()
    for part in text.split(","):
        m = re.fullmatch(r"\s*(-?[0-9]+)\s*(?:-\s*(-?[0-9]+)\s*)?", part)
        if m is None:
            raise ClusterError(f"--frames {text}: expected A-B, N or a list like 1-10,20")
        a = int(m.group(1))
        b = a if m.group(2) is None else int(m.group(2))
        for v in (a, b):
            if not (MIN_FRAME <= v <= MAX_FRAME):
                raise ClusterError(
                    f"--frames {text}: frame {v} is outside Blender's range "
                    f"{MIN_FRAME}..{MAX_FRAME}"
                )
        if b < a:
            raise ClusterError(f"--frames {text}: range {a}-{b} ends before it starts")
        if len(frames) + (b - a + 1) > MAX_FRAMES:
            raise ClusterError(f"--frames {text}: more than {MAX_FRAMES} frames in one run")
        for f in range(a, b + 1):
            if f in seen:
                raise ClusterError(f"--frames {text}: frame {f} is asked for twice")
            seen.add(f)
            frames.append(f)
    return frames


def frame_path(pattern: Path, frame: int) -> Path:
    """The output of one frame: the last run of '#' in the file name becomes the frame number,
    zero-padded to the run's length (Blender's rule: out_####.exr -> out_0007.exr; a longer
    number is not cut, a negative one keeps its sign: out_-007.exr)."""
    runs = list(re.finditer(r"#+", pattern.name))
    if not runs:
        raise ClusterError(
            f"--frames: the output {pattern} needs '#' where the frame number "
            "goes (e.g. out_####.exr)"
        )
    r = runs[-1]
    name = pattern.name[: r.start()] + f"{frame:0{len(r.group())}d}" + pattern.name[r.end() :]
    return pattern.with_name(name)


# --- what a worker runs ------------------------------------------------------------------------


def source_digest(root: Path = PACKAGE_ROOT) -> str:
    """SHA-256 over the core's sources (and the package's __init__): what makes the pixels."""
    h = hashlib.sha256()
    for path in sorted(
        [root / "__init__.py", root / "distributed.py", *(root / "core").glob("*.py")]
    ):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()


def _version(name: str):
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:
        return None


def worker_facts() -> dict:
    """What decides a tile's bytes in this process (run on every worker; also here)."""
    import numpy

    facts = {
        "python": "{}.{}".format(*sys.version_info[:2]),
        "numpy": numpy.__version__,
        "lightcuts_engine": source_digest(),
        "bpy": "bpy" in sys.modules,
    }
    for name in ("embreex", "numba", "llvmlite"):
        facts[name] = _version(name)
    return facts


def check_workers_match(client) -> int:
    """Every worker runs what this process runs; the number of workers. ClusterError if not."""
    try:
        remote = client.run(worker_facts)
    except Exception as e:  # typically: the workers cannot import lightcuts_engine
        from .core.report import message_line

        raise ClusterError(
            f"the Dask workers cannot run the renderer ({type(e).__name__}: "
            f"{message_line(e)}); they need numpy, embreex, numba and "
            "lightcuts_engine on their PYTHONPATH (README: Render farms)"
        ) from None
    mine = worker_facts()
    for address, facts in sorted(remote.items()):
        for key in ("python", "numpy", "embreex", "numba", "llvmlite"):
            if facts.get(key) != mine[key]:
                raise ClusterError(
                    f"Dask worker {address} has {key} {facts.get(key)}, this "
                    f"process {mine[key]}: its tiles would not match a local "
                    "render"
                )
        if facts["lightcuts_engine"] != mine["lightcuts_engine"]:
            raise ClusterError(
                f"Dask worker {address} imports other lightcuts_engine core "
                "sources than this process (another checkout or version on its "
                "PYTHONPATH)"
            )
    return len(remote)


# --- clusters ------------------------------------------------------------------------------------


def start_local_cluster(n: int):
    """A LocalCluster of n worker processes (one thread each: a tile is single-threaded, the
    processes are the parallelism) on this machine; the caller must close() it."""
    distributed = require_dask()
    try:
        # No dashboard (it needs bokeh); the scheduler's plain HTTP server on a free port (by
        # default it takes 8787 and warns when another cluster has it); this machine only. No
        # memory limit: one machine, the memory a local render would use anyway (the nanny
        # would otherwise kill a big frame's worker).
        return distributed.LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            scheduler_kwargs={"dashboard_address": ":0"},
            memory_limit=0,
            silence_logs=logging.CRITICAL,
        )
    except Exception as e:
        from .core.report import message_line

        raise ClusterError(
            f"--workers {n}: could not start a local Dask cluster "
            f"({type(e).__name__}: {message_line(e)})"
        ) from None


def connect(address: str, timeout: float = CONNECT_TIMEOUT, need_workers: bool = True):
    """A Client of the scheduler at `address` with at least one worker; ClusterError if not."""
    distributed = require_dask()
    import warnings

    try:
        with warnings.catch_warnings():  # version mismatches: check_workers_match says them
            warnings.simplefilter("ignore")
            client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except Exception as e:
        from .core.report import message_line

        why = message_line(e) or type(e).__name__
        raise ClusterError(
            f"--cluster {address}: cannot reach a Dask scheduler there ({why[:200]})"
        ) from None
    if need_workers:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except Exception:
            client.close()
            raise ClusterError(
                f"--cluster {address}: the scheduler has no workers (none "
                f"joined within {timeout:g} s)"
            ) from None
    return client


def check_cluster(address: str) -> int:
    """Connect, check the workers, disconnect: the command line's check before Blender starts.
    Returns the number of workers."""
    client = connect(address)
    try:
        return check_workers_match(client)
    finally:
        client.close()


# --- the run_tiles hook ----------------------------------------------------------------------


class FrameJob:
    """One prepared frame's tiles on the cluster: submitted at once (so the workers can be busy
    with them while this process exports and prepares the next frame), collected by results().
    The frame is scattered to every worker (broadcast): losing one worker loses none of its
    data (scattered data has no task to recompute it from)."""

    def __init__(self, client, frame, tiles=None, retries: int = RETRIES):
        from .core.pipeline import render_tile

        self.client = client
        tiles = list(frame.tiles if tiles is None else tiles)
        self.finished = queue.Queue()  # filled from the client's event-loop thread
        self.futures = []
        self.remote = None
        if not tiles:
            return
        [self.remote] = client.scatter([frame], broadcast=True, hash=False)
        token = uuid.uuid4().hex[:12]
        try:
            for i, tile in enumerate(tiles):
                fut = client.submit(
                    render_tile,
                    self.remote,
                    tile,
                    retries=retries,
                    key=f"lightcuts-tile-{token}-{i}",
                    pure=False,
                )
                fut.add_done_callback(self.finished.put)
                self.futures.append(fut)
        except BaseException:
            self.cancel()
            raise

    def results(self, should_stop=None):
        """TileResults as they complete; returns early when should_stop() turns true. The
        tiles not yet done are cancelled when this ends, however it ends."""
        try:
            left = len(self.futures)
            while left:
                try:
                    fut = self.finished.get(timeout=POLL_SECONDS)
                except queue.Empty:  # nothing finished meanwhile: is the user waiting?
                    if should_stop is not None and should_stop():
                        return
                    continue
                left -= 1
                result = _result(fut)
                fut.release()
                yield result
                if left and should_stop is not None and should_stop():
                    return
        finally:
            self.cancel()

    def cancel(self):
        rest = [f for f in self.futures if not f.done()]
        if self.remote is not None:
            rest.append(self.remote)
        if rest:
            self.client.cancel(rest)


def dask_tiles(client, retries: int = RETRIES):
    """run_tiles(frame, tiles, should_stop) for core.render.render: every tile a task on the
    cluster, results yielded as they complete. When should_stop() turns true (Esc) or the
    consumer stops (an interrupt, an error), the tiles not yet done are cancelled."""

    def run(frame, tiles, should_stop):
        yield from FrameJob(client, frame, tiles, retries).results(should_stop)

    return run


def _result(fut):
    """A finished tile's result; a failure of the cluster (not of the tile) in one line."""
    try:
        return fut.result()
    except Exception as e:
        name = type(e).__name__
        if name == "KilledWorker":
            raise RuntimeError(
                f"a tile's Dask workers died {_allowed_failures()} times while "
                "rendering it (out of memory? a crash?); giving up"
            ) from None
        if name in ("CancelledError", "FutureCancelledError", "CommClosedError"):
            raise RuntimeError(f"the Dask cluster stopped answering ({name}: {e})") from None
        raise


def _allowed_failures():
    try:
        import dask

        return int(dask.config.get("distributed.scheduler.allowed-failures"))
    except Exception:
        return 3
