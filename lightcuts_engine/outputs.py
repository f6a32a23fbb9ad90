"""Output files of the command line: temporary names, checks of what was written, and the move
into place that never replaces a file without --overwrite — not even under a concurrent render.

bpy-free: the supervising process (cli.py / supervisor.py) checks and moves what the Blender
process wrote, so a crash or a kill of that process can never half-replace a user's file.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import socket
import struct
import zipfile
import zlib
from pathlib import Path

TEMP_PREFIX = ".lightcuts-"


class OutputError(Exception):
    """A file could not be written, or what was written is not what was asked for (exit 1)."""


# --- temporary names ---------------------------------------------------------------------------


def _host() -> str:
    # Temporary names carry host and pid: a stale file on a shared folder is only ever removed by
    # the host that made it, and only once its process is gone.
    return "".join(c if c.isalnum() else "_" for c in socket.gethostname())[:32] or "host"


def temp_name(final: Path, pid: int | None = None, token: str | None = None) -> Path:
    """A unique hidden name next to `final` (same folder: same file system, so the final move is
    a link, not a copy). Nothing is created: Blender creates the file itself, with the umask's
    mode (a reserved mkstemp file is 0600 whatever the umask says). A given `token` (a run's
    random token plus the frame) makes the name reproducible in the Blender process, so an
    animation's names need not all travel on its command line."""
    pid = os.getpid() if pid is None else pid
    token = secrets.token_hex(6) if token is None else token
    return final.parent / f"{TEMP_PREFIX}{_host()}-{pid}-{token}{final.suffix.lower()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove the temporary files of renders killed with SIGKILL (nothing could clean up after
    them): this host's, of processes that no longer exist. Everything else is left alone."""
    removed = []
    prefix = f"{TEMP_PREFIX}{_host()}-"
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(prefix):
            continue
        pid_text = entry.name[len(prefix) :].split("-", 1)[0]
        if not pid_text.isdigit() or _pid_alive(int(pid_text)):
            continue
        try:
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def unlink_quietly(*paths) -> None:
    for p in paths:
        try:
            os.unlink(p)
        except FileNotFoundError:
            pass
        except OSError:
            pass


# --- what was written: checks --------------------------------------------------------------------


def check_exr(path: Path, width: int, height: int, channels) -> None:
    """The EXR Blender wrote holds a width x height image with every expected channel and all
    its pixels can be read (a write cut short by a full disk or a file-size limit leaves a
    header and part of the data: Blender still says 'Saved')."""
    try:
        size = os.path.getsize(path)
    except OSError as e:
        raise OutputError(f"the EXR was not written ({e.strerror})") from None
    if size == 0:
        raise OutputError("the EXR Blender wrote is empty (0 bytes)")
    try:
        import OpenEXR
    except ImportError:
        OpenEXR = None
    if OpenEXR is None:
        _check_exr_magic(path, size)
        return
    try:
        with _quiet_stderr():  # OpenEXR prints its complaints; the caller says it in one line
            f = OpenEXR.File(str(path), separate_channels=True)
        found, shape = set(), None
        if not f.parts:  # what OpenEXR 3.5 returns for a file whose pixels cannot be read
            raise OutputError("its pixels cannot be read")
        for part in f.parts:
            (x0, y0), (x1, y1) = (tuple(int(v) for v in p) for p in part.header["dataWindow"])
            shape = (x1 - x0 + 1, y1 - y0 + 1)
            for name, ch in part.channels.items():
                # Reading the pixels is what finds a truncated file.
                if ch.pixels is None or ch.pixels.size != shape[0] * shape[1]:
                    raise OutputError(f"channel {name} is incomplete")
                found.add(name)
    except OutputError as e:
        raise OutputError(f"the EXR Blender wrote is damaged ({e}, {size} bytes)") from None
    except Exception as e:  # OpenEXR's own errors (truncated, bad header) are RuntimeErrors
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise OutputError(
            f"the EXR Blender wrote is damaged ({first[:160]}; {size} bytes)"
        ) from None
    if shape != (width, height):
        raise OutputError(f"the EXR Blender wrote is {shape[0]}x{shape[1]}, not {width}x{height}")
    missing = sorted(set(channels) - found)
    if missing:
        raise OutputError(
            f"the EXR Blender wrote lacks {len(missing)} channel(s) ({', '.join(missing[:4])}...)"
        )


class _quiet_stderr:
    """File descriptor 2 to /dev/null for a while (C libraries write there directly)."""

    def __enter__(self):
        import sys

        sys.stderr.flush()
        self.saved = os.dup(2)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)

    def __exit__(self, *exc):
        import sys

        sys.stderr.flush()
        os.dup2(self.saved, 2)
        os.close(self.saved)


def _check_exr_magic(path, size) -> None:
    """Without the OpenEXR module (it is in requirements/, but a hand-made environment may lack
    it) only the magic number can be checked."""
    with open(path, "rb") as f:
        if f.read(4) != b"\x76\x2f\x31\x01":
            raise OutputError(f"the EXR Blender wrote is damaged (no EXR magic, {size} bytes)")


def check_png(path: Path, width: int, height: int) -> None:
    """Signature, IHDR size, every chunk's CRC, the image data inflating to exactly the rows a
    width x height image needs, and IEND: a cut-short file fails one of these."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise OutputError(f"the PNG was not written ({e.strerror})") from None
    bad = f"the PNG Blender wrote is damaged ({len(data)} bytes"
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise OutputError(bad + ", no PNG signature)")
    pos, ihdr, idat, ended = 8, None, [], False
    while pos + 12 <= len(data):
        (n,) = struct.unpack_from(">I", data, pos)
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        if len(body) != n or pos + 12 + n > len(data):
            break
        (crc,) = struct.unpack_from(">I", data, pos + 8 + n)
        if zlib.crc32(kind + body) != crc:
            raise OutputError(bad + f", bad CRC in {kind.decode(errors='replace')})")
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            ended = True
            break
        pos += 12 + n
    if ihdr is None or not ended:
        raise OutputError(bad + ", truncated)")
    w, h, depth, colour = ihdr[:4]
    if (w, h) != (width, height):
        raise OutputError(f"the PNG Blender wrote is {w}x{h}, not {width}x{height}")
    samples = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(colour, 4)
    row = 1 + (w * samples * depth + 7) // 8
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error:
        raise OutputError(bad + ", image data does not inflate)") from None
    if ihdr[6] == 0 and len(raw) != row * h:
        raise OutputError(bad + f", {len(raw)} bytes of image data instead of {row * h})")


def check_json(path: Path) -> None:
    try:
        json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise OutputError(f"the render report was not written completely ({e})") from None


def check_npz(path: Path) -> None:
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except (OSError, zipfile.BadZipFile) as e:
        raise OutputError(f"the saved scene is damaged ({e})") from None
    if bad is not None:
        raise OutputError(f"the saved scene is damaged (member {bad})")


# --- the move into place -------------------------------------------------------------------------


class Exists(Exception):
    """The final name was taken while we rendered (another render, another program)."""


def _place(tmp: Path, final: Path, overwrite: bool) -> None:
    if overwrite:
        os.replace(tmp, final)
        return
    try:
        # link() fails with EEXIST instead of replacing: the no-overwrite promise holds even
        # when another render finishes at the same moment (os.replace would silently win).
        os.link(tmp, final)
    except FileExistsError:
        raise Exists(final) from None
    except OSError as e:
        if e.errno not in (
            errno.EPERM,
            errno.ENOTSUP,
            errno.EOPNOTSUPP,
            errno.EXDEV,
            errno.EMLINK,
            errno.ENOSYS,
        ):
            raise
        _copy_exclusive(tmp, final)  # a file system without hard links (FAT, some shares)


def _copy_exclusive(tmp: Path, final: Path) -> None:
    try:
        fd = os.open(final, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        raise Exists(final) from None
    try:
        with os.fdopen(fd, "wb") as dst, open(tmp, "rb") as src:
            while chunk := src.read(1 << 20):
                dst.write(chunk)
            dst.flush()
            os.fsync(dst.fileno())
    except BaseException:
        unlink_quietly(final)
        raise


def commit(pairs, overwrite: bool) -> None:
    """Move every (temporary, final) pair into place, all or nothing: if one final name was
    taken meanwhile, the ones this call already placed are removed again (nothing else had
    them: they were created by link/O_EXCL a moment ago) and Exists is raised. Temporaries are
    removed only once all are placed; on failure they are left to the caller."""
    placed = []
    try:
        for tmp, final in pairs:
            _place(tmp, final, overwrite)
            placed.append(final)
    except BaseException:
        if not overwrite:
            unlink_quietly(*placed)
        raise
    unlink_quietly(*(tmp for tmp, _ in pairs))


# --- comparing renders ---------------------------------------------------------------------------

# Header attributes of Blender's EXR that change with every run, whatever was rendered: the
# stamp metadata's wall-clock date and render time (measured: everything else repeats).
TIME_ATTRIBUTES = ("Date", "RenderTime")


def exr_differences(a: Path, b: Path, ignore=TIME_ATTRIBUTES) -> list[str]:
    """How two EXR files differ: every part's header attribute (but `ignore`) and every
    channel's pixels, bit for bit (their bytes, so NaN or -0.0 count too). [] means the same
    image: the files' bytes then differ only where the ignored attributes are written. Needs
    the OpenEXR module."""
    import OpenEXR

    fa, fb = (OpenEXR.File(str(p), separate_channels=True) for p in (a, b))
    out = []
    if len(fa.parts) != len(fb.parts):
        return [f"{len(fa.parts)} parts vs {len(fb.parts)}"]
    for i, (pa, pb) in enumerate(zip(fa.parts, fb.parts)):
        for key in sorted(set(pa.header) | set(pb.header)):
            if key in ignore:
                continue
            va, vb = pa.header.get(key), pb.header.get(key)
            # repr: the attribute types (channel lists, windows as arrays, enums) have no
            # useful ==; their reprs hold every field.
            if repr(va) != repr(vb):
                out.append(f"part {i} header {key}: {va!r} vs {vb!r}"[:300])
        ca, cb = pa.channels, pb.channels
        for name in sorted(set(ca) | set(cb)):
            if name not in ca or name not in cb:
                out.append(f"part {i} channel {name} in one file only")
                continue
            xa, xb = ca[name].pixels, cb[name].pixels
            if xa.dtype != xb.dtype or xa.shape != xb.shape or xa.tobytes() != xb.tobytes():
                n = int((xa != xb).sum()) if xa.shape == xb.shape else -1
                out.append(f"part {i} channel {name}: {n} values differ")
    return out


def exr_bytes_without(path: Path, ignore=TIME_ATTRIBUTES) -> bytes:
    """The file's bytes with the values of the `ignore` header attributes zeroed (their names,
    types and lengths stay): two renders of the same image give equal results here iff their
    files differ in nothing but those values. Single- and multi-part headers."""
    data = bytearray(Path(path).read_bytes())
    if data[:4] != b"\x76\x2f\x31\x01":
        raise OutputError(f"{path}: not an EXR file")
    (version,) = struct.unpack_from("<I", data, 4)
    multipart = bool(version & 0x1000)
    pos, names = 8, {n.encode() for n in ignore}
    while True:
        if data[pos] == 0:  # an empty attribute name ends a header
            pos += 1
            if not multipart or data[pos] == 0:  # (multi-part: an empty header ends them)
                break
            continue
        end = data.index(0, pos)
        name = bytes(data[pos:end])
        tend = data.index(0, end + 1)
        (size,) = struct.unpack_from("<i", data, tend + 1)
        start = tend + 5
        if name in names:
            data[start : start + size] = bytes(size)
        pos = start + size
    return bytes(data)
