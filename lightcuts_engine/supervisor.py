"""The command line's supervision: Blender works in a child process, this process watches it.

Why: Blender's file reader crashes (SIGSEGV) on some damaged .blend files, and bpy 4.2 itself
crashes at interpreter exit in some sessions after everything was written (GUIDE section 7).
Inside one process either kills the CLI before it can say anything. Here the child reports what
it is doing over a pipe (one JSON object per line: its stage, the files it has written, the exit
code it means to return), so its death is translated into one line and an exit code:

- death while reading the file or its scene data  -> "cannot read X: damaged ...", exit 2;
- death after it said which code it exits with   -> that code (an exit-time crash is absorbed);
- any other death                                -> one line naming a log file, exit 1.

Signals: SIGINT / SIGTERM / SIGHUP sent to this process are passed on to the child once (a
second one kills it); the child runs in its own session so a terminal's Ctrl-C reaches it only
through here, exactly once. If this process is killed outright, the child gets SIGTERM from the
kernel (PR_SET_PDEATHSIG) and removes its temporary files itself.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Signals that mean "the process crashed" (as opposed to being stopped by someone).
CRASH_SIGNALS = {
    getattr(signal, n)
    for n in ("SIGSEGV", "SIGBUS", "SIGABRT", "SIGFPE", "SIGILL")
    if hasattr(signal, n)
}
# (Windows has no SIGHUP.)
FORWARDED = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
EXIT_FOR_SIGNAL = {s: 128 + int(s) for s in FORWARDED}  # 130, 143, 129


def signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def new_log_path() -> Path:
    """Where a failure's traceback goes: the system temp folder, one file per run."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(tempfile.gettempdir()) / f"lightcuts-error-{stamp}-{os.getpid()}.log"


class ChildResult:
    def __init__(self):
        self.stage = None  # the last stage the child announced
        self.messages = {}  # key -> last value (ready, exit, tempdir, ...)
        self.returncode = None
        self.signals = []  # signals this process received while the child ran

    @property
    def exit_code(self):
        return self.messages.get("exit")


def run_child(job: dict, on_message=None) -> ChildResult:
    """Run `python -m lightcuts_engine _worker JOB` and follow its messages until it is gone;
    on_message(msg) sees each message as it arrives (an animation's frames are moved into
    place as they are done)."""
    read_fd, write_fd = os.pipe()
    job = dict(job, message_fd=write_fd, parent_pid=os.getpid())
    result = ChildResult()
    cmd = [sys.executable, "-m", "lightcuts_engine", "_worker", json.dumps(job)]
    env = dict(os.environ, LIGHTCUTS_WORKER="1")  # stdout/stderr are shared with this process
    # Python path: the child must import this very package.
    pkg_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(
        [pkg_root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    )
    old = {}
    proc = None

    def on_signal(signum, frame):
        result.signals.append(signum)
        if proc is None or proc.poll() is not None:
            return
        try:
            if len(result.signals) == 1:
                proc.send_signal(signum)
            else:  # a second signal: stop waiting for a clean end
                proc.kill()
        except ProcessLookupError:
            pass

    for s in FORWARDED:
        old[s] = signal.signal(s, on_signal)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        proc = subprocess.Popen(cmd, pass_fds=(write_fd,), env=env, start_new_session=True)
        os.close(write_fd)
        write_fd = None
        if result.signals:  # arrived between installing the handler and the child existing
            on_signal(result.signals.pop(), None)
        buf = b""
        while True:
            chunk = os.read(read_fd, 65536)  # retried after a signal handler (PEP 475)
            if not chunk:
                break
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if "stage" in msg:
                    result.stage = msg["stage"]
                result.messages.update(msg)
                if on_message is not None:
                    on_message(msg)
        result.returncode = proc.wait()
    finally:
        if write_fd is not None:
            os.close(write_fd)
        os.close(read_fd)
        if proc is not None and proc.poll() is None:  # this process is being torn down
            proc.kill()
            proc.wait()
        for s, h in old.items():
            signal.signal(s, h)
    _remove_blender_tempdir(result)
    return result


def _remove_blender_tempdir(result: ChildResult) -> None:
    """Blender removes its session folder (/tmp/blender_XXXX) at a normal exit only; after a
    crash or a kill it stays behind. The child names it; remove it if it is still there."""
    path = result.messages.get("blender_tempdir")
    if not path:
        return
    p = Path(path)
    if p.name.startswith("blender_") and p.parent == Path(tempfile.gettempdir()) and p.is_dir():
        shutil.rmtree(p, ignore_errors=True)


def _unlink(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def write_log(path: Path, lines) -> Path | None:
    try:
        with open(path, "a") as f:
            f.write("\n".join(lines) + "\n")
        return path
    except OSError:
        return None


def describe_death(result: ChildResult, blend: str | None, log: Path, argv) -> tuple[int, str]:
    """Exit code and the one line for a child that died without saying how it meant to exit."""
    rc = result.returncode
    sig = -rc if rc is not None and rc < 0 else None
    what = signal_name(sig) if sig else f"exit code {rc}"
    reading = result.stage in ("open", "export")
    if (
        reading
        and blend is not None
        and (sig in CRASH_SIGNALS or (result.stage == "open" and rc == 1))
    ):
        # The file's fault, not ours: no log (its only content would be Blender's C stack).
        _unlink(log)
        if sig is None:  # exit 1 at "open": the read watchdog (cli.read_timeout) fired
            timeout = result.messages.get("read_timeout") or 0
            return 2, (
                f"cannot read {blend}: damaged or not a .blend file (reading it did "
                f"not end within {timeout:g} s; LIGHTCUTS_READ_TIMEOUT sets the limit)"
            )
        return 2, f"cannot read {blend}: damaged or not a .blend file"
    hint = (
        "; out of memory? (the kernel's OOM killer sends SIGKILL)" if sig == signal.SIGKILL else ""
    )
    kept = write_log(
        log,
        [
            f"lightcuts: the Blender process ended with {what} while at stage "
            f"'{result.stage}'{hint}",
            f"command: {' '.join(argv)}",
            f"python: {sys.executable} {sys.version.split()[0]}",
        ],
    )
    where = f"; details in {kept}" if kept else ""
    return (
        1,
        f"internal error: the Blender process ended with {what} (stage: "
        f"{result.stage or 'start'}){hint}{where}",
    )
