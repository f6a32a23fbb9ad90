"""The fault table of issue 9: every case of the issue through the real command line, on the bpy
this Python holds. Prints a Markdown table (case -> exit code -> message -> files left behind ->
old output intact?) and writes benchmarks/results/faults-<blender version>.json.

    .venv/blender-4.2/bin/python -m benchmarks.faults
    .venv/blender-5.3/bin/python -m benchmarks.faults [--only damaged,hdri]

Faults inside a render are injected by tests/blender/faultinject/sitecustomize.py. Cases that
could allocate tens of GiB (issue item 3) run with an address-space limit (RLIMIT_AS, 8 GiB) so
that, on a build without the memory estimate, they fail fast instead of swapping the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lightcuts_engine import scenes  # noqa: E402

FAULTS = ROOT / "tests" / "blender" / "faultinject"
FAST = ["--resolution", "32x24", "--set", "indirect=false"]
AS_LIMIT = 8 << 30


def cli(args, fault=None, marker=None, preexec=None, env=None, timeout=600, wait=True):
    e = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(FAULTS)]))
    e.pop("LIGHTCUTS_DEBUG", None)
    if fault:
        e["LIGHTCUTS_TEST_FAULT"] = fault
    if marker:
        e["LIGHTCUTS_TEST_MARKER"] = str(marker)
    e.update(env or {})
    cmd = [sys.executable, "-m", "lightcuts_engine", *map(str, args)]
    if not wait:
        return subprocess.Popen(
            cmd,
            cwd=ROOT,
            env=e,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=preexec,
        )
    return subprocess.run(
        cmd, cwd=ROOT, env=e, capture_output=True, text=True, timeout=timeout, preexec_fn=preexec
    )


def message(stderr: str) -> str:
    """The line a user reads: the first error, else the first warning, else the 'wrote' line."""
    lines = [
        l.strip() for l in stderr.splitlines() if l.startswith("lightcuts: ") and "tiles," not in l
    ]
    for pick in ("error", "internal", "interrupted", "terminated", "warning"):
        for l in lines:
            if l.startswith(f"lightcuts: {pick}"):
                return l
    return lines[0] if lines else ("(Traceback)" if "Traceback" in stderr else "(none)")


def as_limit():
    resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))


class Case:
    """A folder with (optionally) a previous good render; what is left in it afterwards."""

    def __init__(self, root: Path, name: str, good: bool, blend=None, tmp_root=None):
        self.dir = root / name
        self.dir.mkdir(parents=True)
        self.out = self.dir / "out.exr"
        self.saved = None
        # The case's own temp folder (TMPDIR): its logs and Blender's session folders are
        # counted there, apart from any other process's.
        self.tmp = (tmp_root or root) / f"{name}.tmp"
        self.tmp.mkdir()
        if good:
            args = ["render"] + ([blend] if blend else []) + ["-o", self.out, *FAST]
            proc = self.cli(args)
            assert proc.returncode == 0, proc.stderr
            self.saved = {p: p.read_bytes() for p in self.dir.iterdir()}

    def cli(self, args, env=None, **kw):
        return cli(args, env=dict(env or {}, TMPDIR=str(self.tmp)), **kw)

    def result(self, item, case, code, msg, expected=()):
        expected = {
            self.out.name,
            self.out.with_suffix(".png").name,
            self.out.with_suffix(".json").name,
            *expected,
        }
        left = sorted(p.name for p in self.dir.iterdir() if p.name not in expected)
        for p in sorted(self.tmp.iterdir()):
            if p.name.startswith("lightcuts-error-"):
                left.append(f"log {p.name}" + ("" if p.stat().st_size else " (empty)"))
            else:
                left.append(f"{tempfile.gettempdir()}/{p.name}" + ("/" if p.is_dir() else ""))
        if self.saved is None:
            intact = "n/a"
        else:
            intact = (
                "yes"
                if all(p.exists() and p.read_bytes() == d for p, d in self.saved.items())
                else "NO"
            )
        return {
            "item": item,
            "case": case,
            "exit": code,
            "message": msg[:220],
            "left": ", ".join(left) or "nothing",
            "old_output_intact": intact,
        }


def wait_marker(marker: Path, proc, timeout=300):
    t = time.time() + timeout
    while not marker.exists():
        if proc.poll() is not None or time.time() > t:
            return False
        time.sleep(0.05)
    return True


# --- scenes ----------------------------------------------------------------------------------

small_scene = scenes.plane_cube_scene


def save(path: Path) -> Path:
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=False)
    return path


def make_blends(folder: Path) -> dict:
    b = {}
    small_scene()
    b["small"] = save(folder / "small.blend")
    scene, _ = small_scene()
    light = next(o for o in scene.objects if o.type == "LIGHT")
    light.data.type = "AREA"
    if hasattr(light.data, "lightcuts"):
        light.data.lightcuts.samples = 2**31 - 1
    else:
        light.data["lightcuts_samples"] = 2**31 - 1
    b["area_samples"] = save(folder / "area_samples.blend")
    scene, _ = small_scene()
    hdri_dir = Path(bpy.utils.system_resource("DATAFILES")) / "studiolights" / "world"
    tree = scene.world.node_tree
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(str(hdri_dir / "night.exr"))
    tree.links.new(env.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    b["hdri"] = save(folder / "hdri.blend")
    scene, _ = small_scene()
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.use_border = True
    scene.render.border_min_x, scene.render.border_max_x = 0.25, 0.7
    scene.render.border_min_y, scene.render.border_max_y = 0.1, 0.9
    b["border"] = save(folder / "border.blend")
    scene, cam = small_scene()
    cam.scale = (0, 0, 0)
    b["camera_zero"] = save(folder / "camera_zero.blend")
    scene, cam = small_scene()
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 0.0
    b["ortho_zero"] = save(folder / "ortho_zero.blend")
    scene = scenes.empty_scene()
    scenes.add_plane(material=scenes.diffuse_material())
    scenes.add_light("POINT", energy=3e38, location=(0, 0, 0.02))
    scenes.add_camera()
    b["huge_light"] = save(folder / "huge_light.blend")
    scene, cam = small_scene()
    fc = cam.driver_add("location", 2)
    fc.driver.type = "SCRIPTED"
    fc.driver.expression = "max([4.0, 3.5])"  # not a simple expression: blocked
    b["driver"] = save(folder / "driver.blend")
    from lightcuts_engine import demo

    demo.build_demo_scene()
    b["demo"] = save(folder / "demo.blend")
    return b


# --- the cases --------------------------------------------------------------------------------


def run_cases(root: Path, only=None) -> list:
    blends = make_blends(root)
    rows = []

    def want(key):
        return only is None or key in only

    def simple(
        item,
        key,
        case,
        args,
        good=False,
        fault=None,
        preexec=None,
        blend=None,
        expected=(),
        env=None,
    ):
        if not want(key):
            return
        c = Case(root, key, good, blend=blend)
        a = [str(x).replace("{out}", str(c.out)) for x in args]
        proc = c.cli(a, fault=fault, preexec=preexec, env=env)
        rows.append(c.result(item, case, proc.returncode, message(proc.stderr), expected))

    small = blends["small"]
    # 1. exceptions and signals
    for exc in ("MemoryError", "ZeroDivisionError", "KeyboardInterrupt"):
        simple(
            1,
            f"raise_{exc}",
            f"{exc} raised inside the render (tile 1)",
            ["render", small, "-o", "{out}", "--overwrite", *FAST],
            good=True,
            blend=small,
            fault=f"raise:{exc}",
        )
    simple(
        1,
        "segv_render",
        "SIGSEGV inside the render",
        ["render", small, "-o", "{out}", "--overwrite", *FAST],
        good=True,
        blend=small,
        fault="segv:render",
    )
    for sig in (signal.SIGINT, signal.SIGTERM):
        key = f"signal_{sig.name}"
        if want(key):
            c = Case(root, key, True, blend=small)
            marker = c.dir.parent / f"{key}.marker"
            p = c.cli(
                ["render", small, "-o", c.out, "--overwrite", *FAST],
                fault="pause:1",
                marker=marker,
                wait=False,
            )
            wait_marker(marker, p)
            p.send_signal(sig)
            _, err = p.communicate(timeout=300)
            rows.append(
                c.result(1, f"{sig.name} to the CLI during the render", p.returncode, message(err))
            )
    # 2. output never lost or half-written
    simple(
        2,
        "fsize",
        "EXR cut short: file-size limit 16 KiB (RLIMIT_FSIZE)",
        [
            "render",
            small,
            "-o",
            "{out}",
            "--overwrite",
            "--resolution",
            "64x48",
            "--set",
            "indirect=false",
        ],
        good=True,
        blend=small,
        preexec=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (16384, 16384)),
    )
    if want("disk_full"):
        rows.append(disk_full(root, small))
    if want("concurrent"):
        rows.append(concurrent(root, small))
    if want("kill9"):
        c = Case(root, "kill9", True, blend=small)
        marker = c.dir.parent / "kill9.marker"
        p = c.cli(
            ["render", small, "-o", c.out, "--overwrite", *FAST],
            fault="pause:written",
            marker=marker,
            wait=False,
        )
        wait_marker(marker, p)
        child = int(marker.read_text())
        p.kill()
        p.communicate()
        t = time.time() + 60
        while _alive(child) and time.time() < t:
            time.sleep(0.1)
        rows.append(
            c.result(
                2, "SIGKILL of the CLI while the temporary EXR exists", p.returncode, "(killed)"
            )
        )
    if want("stale"):
        c = Case(root, "stale", False)
        dead = subprocess.Popen(["true"])
        dead.wait()
        from lightcuts_engine.outputs import _host

        stale = c.dir / f".lightcuts-{_host()}-{dead.pid}-0123456789ab.exr"
        stale.write_bytes(b"partial")
        proc = c.cli(["render", small, "-o", c.out, *FAST])
        rows.append(
            c.result(
                2,
                "a stale temporary file of a killed render in the folder",
                proc.returncode,
                message(proc.stderr),
            )
        )
    if want("save_scene_exists"):
        c = Case(root, "save_scene_exists", False)
        npz = c.dir / "scene.npz"
        npz.write_bytes(b"keep")
        proc = c.cli(["render", small, "-o", c.out, *FAST, "--save-scene", npz])
        row = c.result(
            2,
            "--save-scene to an existing file, no --overwrite",
            proc.returncode,
            message(proc.stderr),
            expected=("scene.npz",),
        )
        row["old_output_intact"] = "yes" if npz.read_bytes() == b"keep" else "NO"
        row["message"] += (
            " (before the render)" if "tiles" not in proc.stderr else " (AFTER the render)"
        )
        rows.append(row)
    if want("umask"):
        c = Case(root, "umask", False)
        npz = c.dir / "scene.npz"
        proc = c.cli(
            ["render", small, "-o", c.out, *FAST, "--save-scene", npz],
            preexec=lambda: os.umask(0o027),
        )
        modes = ", ".join(
            f"{p.suffix} {p.stat().st_mode & 0o777:o}"
            for p in sorted(c.dir.iterdir())
            if not p.name.startswith(".")
        )
        rows.append(
            c.result(2, "umask 027: file modes", proc.returncode, modes, expected=("scene.npz",))
        )
    # 3. memory (address space limited to 8 GiB for safety)
    for key, case, extra, blend in (
        ("vpl_count", "--set vpl_count=2147483647", ["--set", "vpl_count=2147483647"], small),
        ("world_lights", "--set world_lights=2e9", ["--set", "world_lights=2e9"], blends["hdri"]),
        ("samples", "--set samples=2e9", ["--set", "samples=2e9"], small),
        ("area_samples", "area light Samples 2^31-1 in the .blend", [], blends["area_samples"]),
    ):
        simple(
            3,
            f"mem_{key}",
            case,
            ["render", blend, "-o", "{out}", "--resolution", "32x24", *extra],
            preexec=as_limit,
        )
    simple(
        3,
        "mem_resolution",
        "--resolution 20000x20000",
        ["render", small, "-o", "{out}", "--resolution", "20000x20000", "--set", "indirect=false"],
        preexec=as_limit,
    )
    # 4. damaged files
    if want("damaged"):
        rows.append(damaged(root, blends["demo"]))
    simple(
        4,
        "driver",
        "blocked scripted driver (bpy 4.2 crashes at exit)",
        ["render", blends["driver"], "-o", "{out}", *FAST],
    )
    # 5. untrusted .npz scenes (the core's Scene.load, as a worker calls it)
    if want("npz"):
        rows.extend(npz_cases(root))
    # 6-8 (export side)
    simple(
        6,
        "hdri",
        "world: the wheel's night.exr (seed 0)",
        ["render", blends["hdri"], "-o", "{out}", *FAST, "--set", "world_lights=256"],
    )
    simple(
        7,
        "border",
        "border x 0.25-0.7 on 160x120",
        ["render", blends["border"], "-o", "{out}", "--set", "indirect=false"],
    )
    simple(
        8,
        "huge_light",
        "a 3e38 W light 2 cm over the floor",
        ["render", blends["huge_light"], "-o", "{out}", *FAST],
    )
    simple(
        8,
        "camera_zero",
        "camera scaled to 0",
        ["render", blends["camera_zero"], "-o", "{out}", *FAST],
    )
    simple(
        8, "ortho_zero", "ortho_scale = 0", ["render", blends["ortho_zero"], "-o", "{out}", *FAST]
    )
    simple(
        8,
        "frame_outside",
        "--frame 1000 (scene range 1-250)",
        ["render", small, "-o", "{out}", *FAST, "--frame", "1000"],
    )
    # 9. display: the stage times of a headless render
    if want("display"):
        c = Case(root, "display", False)
        proc = c.cli(["render", blends["demo"], "-o", c.out, "--resolution", "160x120"])
        sec = (
            json.loads(c.out.with_suffix(".json").read_text())["seconds"]
            if proc.returncode == 0
            else {}
        )
        rows.append(
            c.result(
                9,
                "demo 160x120 headless: display / pass copy seconds",
                proc.returncode,
                f"display {sec.get('display', 0):.4f} s, total {sec.get('total', 0):.2f} s",
            )
        )
    rows.append(
        {
            "item": 10,
            "case": "tests that cannot fail",
            "exit": "-",
            "message": "not a command-line case: see tests/core (h9input)",
            "left": "-",
            "old_output_intact": "-",
        }
    )
    return rows


def _alive(pid):
    try:
        os.kill(pid, 0)
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except (ProcessLookupError, OSError):
        return False


def disk_full(root: Path, small: Path) -> dict:
    """A 1 MiB tmpfs holding a good render, then filled up: the next render's EXR does
    not fit (ENOSPC, a real full disk). Needs root and mount; otherwise the row says so."""
    mnt = root / "tiny"
    mnt.mkdir()
    if (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True
        ).returncode
        != 0
    ):
        return {
            "item": 2,
            "case": "disk full (tmpfs)",
            "exit": "-",
            "message": "skipped: cannot mount a tmpfs here",
            "left": "-",
            "old_output_intact": "-",
        }
    try:
        c = Case(mnt, "disk_full", True, blend=small, tmp_root=root)
        st = os.statvfs(mnt)
        filler = mnt / "filler"
        filler.write_bytes(b"\0" * max(0, st.f_bavail * st.f_frsize - 2048))
        proc = c.cli(["render", small, "-o", c.out, "--overwrite", *FAST])
        return c.result(
            2, "disk full: tmpfs, less than a page free", proc.returncode, message(proc.stderr)
        )
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


def concurrent(root: Path, small: Path) -> dict:
    c = Case(root, "concurrent", False)
    procs, markers = [], []
    for k, res in enumerate(("32x24", "40x30")):
        marker = c.dir.parent / f"concurrent{k}.marker"
        markers.append(marker)
        procs.append(
            c.cli(
                ["render", small, "-o", c.out, "--resolution", res, "--set", "indirect=false"],
                fault="gate",
                marker=marker,
                wait=False,
            )
        )
    for m, p in zip(markers, procs):
        wait_marker(m, p)
    for m in markers:
        Path(str(m) + ".go").touch()
    res = [(p.wait(), p.communicate()[1]) for p in procs]
    codes = [r[0] for r in res]
    loser = next((message(e) for code, e in res if code != 0), "both exit 0")
    row = c.result(
        2, "two renders to one -o at once, no --overwrite", "/".join(map(str, codes)), loser
    )
    ok = sorted(codes) == [0, 1]
    row["old_output_intact"] = "first kept" if ok else "NO (replaced)"
    return row


def damaged(root: Path, demo: Path) -> dict:
    """16 copies of the demo .blend with 1-64 random bytes flipped in its data blocks."""
    c = Case(root, "damaged", False)
    data = demo.read_bytes()
    rng = np.random.default_rng(0)
    end = data.rfind(b"DNA1")
    counts, worst = {}, []
    for k in range(16):
        buf = bytearray(data)
        for pos in rng.integers(12, end, int(rng.integers(1, 65))):
            buf[pos] ^= int(rng.integers(1, 256))
        path = c.dir / f"d{k}.blend"
        path.write_bytes(bytes(buf))
        proc = c.cli(
            ["render", path, "-o", c.dir / f"o{k}.exr", *FAST], env={"LIGHTCUTS_READ_TIMEOUT": "60"}
        )
        msg = message(proc.stderr)
        kind = (
            "crash -> 'damaged'"
            if msg.endswith("damaged or not a .blend file")
            else "timeout -> 'damaged'"
            if "did not end within" in msg
            else "cannot open"
            if "cannot open" in msg
            else f"exit {proc.returncode}"
        )
        counts[kind] = counts.get(kind, 0) + 1
        if proc.returncode not in (0, 2) or "Traceback" in proc.stderr:
            worst.append((k, proc.returncode, msg))
        path.unlink()
        for p in c.dir.glob(f"o{k}.*"):
            p.unlink()
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    return c.result(
        4,
        "16 copies of the demo .blend, 1-64 bytes flipped (seed 0)",
        "0/2 only" if not worst else f"others: {worst}",
        summary,
    )


def npz_cases(root: Path) -> list:

    rows = []
    base = root / "npz"
    base.mkdir()
    scenes.empty_scene()
    rows_src = [
        ("huge declared array (11 KB file, 7.45 GiB declared)", "huge"),
        ("triangle index out of range", "badtri"),
    ]
    good = base / "good.npz"
    small_scene()
    from lightcuts_engine.export import export_scene

    core, _ = export_scene(bpy.context.evaluated_depsgraph_get())
    core.save(str(good))
    for case, kind in rows_src:
        path = base / f"{kind}.npz"
        with np.load(good) as d:
            arrays = {k: d[k] for k in d.files}
        if kind == "badtri":
            arrays["triangles"] = arrays["triangles"] + 10**6
            np.savez_compressed(path, **arrays)
        else:
            np.savez_compressed(path, **arrays)
            _declare_huge(path)
        code = (
            "import sys; from lightcuts_engine.core.scene import Scene; "
            "from lightcuts_engine.core.render import render; "
            f"s = Scene.load({str(path)!r}); out = render(s); print('rendered')"
        )
        proc = subprocess.run(
            [sys.executable, "-c", code],
            cwd=ROOT,
            capture_output=True,
            text=True,
            preexec_fn=as_limit,
            timeout=600,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )
        last = (proc.stderr.strip().splitlines() or ["(none)"])[-1]
        rows.append(
            {
                "item": 5,
                "case": f".npz: {case}",
                "exit": proc.returncode,
                "message": (proc.stdout.strip() or last)[:220],
                "left": "nothing",
                "old_output_intact": "n/a",
            }
        )
    return rows


def _declare_huge(path: Path) -> None:
    """Rewrite the vertices member's .npy header to declare 1e9 x 2 float32 (7.45 GiB)."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    header = b"{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 2), }"
    header += b" " * (118 - len(header) - 1) + b"\n"
    members["vertices.npy"] = (
        b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + b"\0" * 1024
    )
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for n, data in members.items():
            z.writestr(n, data)


def markdown(rows, version) -> str:
    out = [
        f"Blender {version}",
        "",
        "| # | case | exit | message | files left behind | old output intact? |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        msg = r["message"].replace("|", "\\|")
        out.append(
            f"| {r['item']} | {r['case']} | {r['exit']} | {msg} | {r['left']} | "
            f"{r['old_output_intact']} |"
        )
    return "\n".join(out)


def combined(results: Path) -> str:
    """One table for every version measured (results/faults-*.json), for the README: exit
    codes side by side, the message and files of the first version (paths shortened)."""
    import re

    runs = [json.loads(p.read_text()) for p in sorted(results.glob("faults-*.json"))]
    vers = [r["blender"].split()[0] for r in runs]
    out = [
        "| # | case | " + " | ".join(f"exit {v}" for v in vers) + " | message | files left "
        "behind | old output intact? |",
        "|---" * (5 + len(vers)) + "|",
    ]

    def short(t):
        t = re.sub(r"/tmp/lightcuts-faults-[^/ ]+/[^/ ]+\.tmp/", "$TMPDIR/", t)
        t = re.sub(r"/tmp/lightcuts-faults-[^/ ]+/", "…/", t)
        return re.sub(r"-\d{8}-\d{6}-\d+", "-…", t).replace("|", "\\|")

    for i, row in enumerate(runs[0]["rows"]):
        others = [r["rows"][i] for r in runs]
        intact = "/".join(dict.fromkeys(str(o["old_output_intact"]) for o in others))
        left = "/".join(dict.fromkeys(short(o["left"]) for o in others))
        msgs = dict.fromkeys(short(o["message"]) for o in others)
        out.append(
            f"| {row['item']} | {row['case']} | "
            + " | ".join(str(o["exit"]) for o in others)
            + f" | {' / '.join(msgs)} | {left} | {intact} |"
        )
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", help="comma-separated case keys")
    ap.add_argument(
        "--combine",
        action="store_true",
        help="print the table of every version in benchmarks/results/faults-*.json and exit",
    )
    args = ap.parse_args()
    if args.combine:
        print(combined(ROOT / "benchmarks" / "results"))
        return 0
    only = set(args.only.split(",")) if args.only else None
    version = bpy.app.version_string
    with tempfile.TemporaryDirectory(prefix="lightcuts-faults-") as tmp:
        rows = run_cases(Path(tmp), only)
    print(markdown(rows, version))
    results = ROOT / "benchmarks" / "results"
    results.mkdir(exist_ok=True)
    name = f"faults-{bpy.app.version[0]}.{bpy.app.version[1]}.json"
    (results / name).write_text(json.dumps({"blender": version, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
