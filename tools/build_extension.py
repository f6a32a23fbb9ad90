#!/usr/bin/env python3
"""Build the Blender extension package(s) of Lightcuts, with the embreex and numba wheels bundled.

    python tools/build_extension.py [--out dist] [--platforms linux-x64,windows-x64,...]
                                    [--python-versions 3.11,3.13] [--single] [--no-wheels]
                                    [--cache DIR] [--lenient]

Output (default): one package per platform, named as Blender's own
`blender --command extension build --split-platforms` names them:

    dist/lightcuts-<version>-linux_x64.zip   -windows_x64.zip   -macos_arm64.zip   -macos_x64.zip

Each holds, at the zip root, the add-on package (everything in lightcuts_engine/ except caches and
dot-files, symlinks dereferenced), `wheels/` with that platform's wheels of every project in
WHEELS (one per project and CPython version) and a generated `blender_manifest.toml`: the source
manifest plus top-level
`platforms = ["<platform>"]` and `wheels = ["./wheels/<file>.whl", ...]`.

`--single` builds one `dist/lightcuts-<version>.zip` for all the platforms instead (every wheel,
~4x the size of one platform's package). `--no-wheels` builds `dist/lightcuts-<version>.zip`
without wheels or platforms (embreex must then be installed into Blender's Python by hand).

Wheels are fetched unmodified from PyPI with `pip download --only-binary=:all: --no-deps
--python-version X.Y --platform <tag> <project>==<version>` into dist/wheels-cache/, so re-runs are
offline. A platform missing a *required* wheel (embreex) for one of the Python versions is reported
and left out; a platform missing an *optional* one (numba, llvmlite: none for macOS x86_64 since
numba 0.63) is built without that project, which the summary says (the add-on then runs the NumPy
cut path there).
Archives are deterministic: sorted entries, fixed timestamps and permissions.
Needs Python >= 3.11 (tomllib) and, to download, pip in the running interpreter.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.util
import os
import re
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_DIR = ROOT / "lightcuts_engine"
MANIFEST = ROOT / "blender_manifest.toml"
MANIFEST_NAME = "blender_manifest.toml"

# (project, version, required). Required: a platform without it is left out. Optional: the
# platform is built without it (and without the optional projects it goes with: numba needs
# llvmlite, so an optional project is bundled for a platform only if every optional one has a
# wheel there for every Python version). numba/llvmlite: the compiled cut kernels
# (core/kernels.py falls back to NumPy where they cannot load).
WHEELS = (
    ("embreex", "4.4.0.post1", True),
    ("numba", "0.68.1", False),
    ("llvmlite", "0.50.0", False),
)
PYTHON_VERSIONS = ("3.11", "3.13")  # Blender 4.2 LTS ships CPython 3.11, 5.3 ships 3.13

# Blender platform -> pip `--platform` tags to offer (pip picks the best matching wheel).
# Linux: Blender 4.2+ itself needs glibc 2.28, so manylinux_2_28 is the baseline.
# macOS: Blender 4.2 runs on macOS 11.2+; offering 11..15 lets pip accept a wheel built for any of
# those minimums (embreex 4.4.0.post1 publishes macosx_13_0 only: noted in the summary).
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64"],
    "linux-arm64": ["manylinux_2_28_aarch64"],
    "windows-x64": ["win_amd64"],
    "windows-arm64": ["win_arm64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in (11, 12, 13, 14, 15)],
    "macos-x64": [f"macosx_{v}_0_x86_64" for v in (11, 12, 13, 14, 15)],
}
DEFAULT_PLATFORMS = ("linux-x64", "windows-x64", "macos-arm64", "macos-x64")
# The values Blender's manifest documentation lists for `platforms`.
BLENDER_PLATFORMS = {
    "windows-x64",
    "windows-arm64",
    "macos-arm64",
    "macos-x64",
    "linux-x64",
    "linux-arm64",
}
WHEEL_PLATFORM_ARCH = {  # Blender platform -> (wheel platform tag prefix, architecture suffix)
    "linux-x64": ("manylinux", "x86_64"),
    "linux-arm64": ("manylinux", "aarch64"),
    "windows-x64": ("win", "amd64"),
    "windows-arm64": ("win", "arm64"),
    "macos-arm64": ("macosx", "arm64"),
    "macos-x64": ("macosx", "x86_64"),
}

ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest date a zip can hold: fixed, so builds repeat
EXCLUDE_DIRS = {"__pycache__"}
EXCLUDE_SUFFIXES = (".pyc", ".pyo", ".zip", ".blend1")


class BuildError(Exception):
    pass


# ---------------------------------------------------------------------------------------------
# Manifest


def read_manifest():
    text = MANIFEST.read_text(encoding="utf-8")
    data = tomllib.loads(text)
    for key in ("id", "version", "schema_version", "type"):
        if key not in data:
            raise BuildError(f"{MANIFEST}: missing `{key}`")
    for key in ("platforms", "wheels"):
        if key in data:
            raise BuildError(
                f"{MANIFEST}: `{key}` is generated by this tool, remove it from the source manifest"
            )
    if "build" in data and "generated" in data["build"]:
        raise BuildError(f"{MANIFEST}: [build.generated] is reserved by Blender")
    return text, data


def toml_string(s):
    if any(c in s for c in '"\\\n') or not s.isprintable():
        raise BuildError(f"unexpected characters in {s!r}")
    return f'"{s}"'


def generated_manifest(text, data, platforms, wheel_paths):
    """The source manifest with top-level `platforms` and `wheels` added (before the first table,
    where top-level keys must go in TOML); checked by re-parsing."""
    if not platforms and not wheel_paths:
        return text
    lines = ["", "# Generated by tools/build_extension.py."]
    if platforms:
        lines.append("platforms = [" + ", ".join(toml_string(p) for p in platforms) + "]")
    if wheel_paths:
        lines.append("wheels = [")
        lines += [f"  {toml_string(w)}," for w in wheel_paths]
        lines.append("]")
    block = "\n".join(lines) + "\n\n"
    m = re.search(r"^[ \t]*\[", text, re.MULTILINE)
    if m is None:
        out = text.rstrip("\n") + "\n" + block
    else:
        head = text[: m.start()].rstrip("\n") + "\n"
        out = head + block + text[m.start() :]
    parsed = tomllib.loads(out)
    expect = dict(data)
    if platforms:
        expect["platforms"] = list(platforms)
    if wheel_paths:
        expect["wheels"] = list(wheel_paths)
    if parsed != expect:
        raise BuildError(
            "internal error: the generated manifest does not parse back to the "
            "source manifest plus platforms/wheels"
        )
    return out


def check_manifest(data, zip_names):
    """Blender's rules for the generated fields (Extensions > Python Wheels, manifest reference)."""
    errors = []
    for p in data.get("platforms", []):
        if p not in BLENDER_PLATFORMS:
            errors.append(f"platforms: unknown value {p!r}")
    for w in data.get("wheels", []):
        name = w.rsplit("/", 1)[-1]
        if not w.startswith("./wheels/") or "\\" in w or '"' in w:
            errors.append(f"wheels: {w!r} must be a relative ./wheels/ path with forward slashes")
        if not name.endswith(".whl") or not 5 <= len(name[:-4].split("-")) <= 6:
            errors.append(f"wheels: {name!r} does not follow the wheel file name spec")
        if w[2:] not in zip_names:
            errors.append(f"wheels: {w!r} is not in the archive")
    if "__init__.py" not in zip_names:
        errors.append("no __init__.py at the archive root")
    if errors:
        raise BuildError("manifest check failed:\n  " + "\n  ".join(errors))


def strict_manifest_problems(data):
    """Rules Blender enforces only strictly (`extension build`/`validate`, extensions.blender.org),
    not when installing: the tagline is at most 64 characters and ends alphanumeric or in a
    closing bracket."""
    problems = []
    tagline = data.get("tagline", "")
    if len(tagline) > 64:
        problems.append(f"tagline is {len(tagline)} characters, Blender allows 64: {tagline!r}")
    if tagline and not (tagline[-1].isalnum() or tagline[-1] in ")]}"):
        problems.append(f"tagline must not end with punctuation: {tagline!r}")
    return problems


# ---------------------------------------------------------------------------------------------
# Wheels


def wheel_tags(filename):
    parts = filename[:-4].split("-")
    return parts[-3], parts[-2], parts[-1]  # python, abi, platform (may be dotted compound)


def wheel_fits(filename, platform, py):
    python_tag, _abi, plat = wheel_tags(filename)
    if python_tag != "cp" + py.replace(".", ""):
        return False
    prefix, arch = WHEEL_PLATFORM_ARCH[platform]
    return any(t.startswith(prefix) and t.endswith("_" + arch) for t in plat.split("."))


_index_checked = set()


def check_index_reachable(project, version):
    """Raise unless the package index lists project==version (once per project and run)."""
    if project in _index_checked:
        return
    r = subprocess.run(
        [sys.executable, "-m", "pip", "index", "versions", "--disable-pip-version-check", project],
        capture_output=True,
        text=True,
    )
    if "no such command" in (r.stderr + r.stdout).lower():
        _index_checked.add(project)  # old pip: cannot tell, trust the answer
        return
    listed = re.search(r"Available versions:(.*)", r.stdout)
    if (
        r.returncode != 0
        or not listed
        or version not in [v.strip() for v in listed.group(1).split(",")]
    ):
        raise BuildError(
            f"the package index does not list {project}=={version} "
            f"(offline?): {(r.stdout + r.stderr).strip()}"
        )
    _index_checked.add(project)


def fetch_wheel(cache, platform, py, log, project, version):
    """Path of the cached wheel for (platform, python), downloading it once; None if PyPI has
    no such wheel (asked again on every run: only found wheels are cached)."""
    d = cache / f"cp{py.replace('.', '')}-{platform}"

    def cached():
        found = sorted(
            p for p in d.glob(f"{project}-{version}-*.whl") if wheel_fits(p.name, platform, py)
        )
        return found[-1] if found else None

    if (w := cached()) is not None:
        return w
    d.mkdir(parents=True, exist_ok=True)
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--disable-pip-version-check",
        "--only-binary=:all:",
        "--no-deps",
        "--python-version",
        py,
    ]
    for tag in PLATFORM_TAGS[platform]:
        cmd += ["--platform", tag]
    cmd += [f"{project}=={version}", "-d", str(d)]
    log(f"downloading {project}=={version} for CPython {py} {platform} ...")
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        network = (
            "NewConnectionError",
            "Failed to establish",
            "name resolution",
            "ConnectTimeout",
            "ReadTimeout",
            "Max retries",
            "ProxyError",
            "SSLError",
        )
        if "No matching distribution" in r.stderr and not any(n in r.stderr for n in network):
            with contextlib.suppress(OSError):
                d.rmdir()  # leave no empty directory behind
            check_index_reachable(project, version)  # offline also says "No matching ..."
            return None
        raise BuildError(f"pip download failed ({' '.join(cmd)}):\n{r.stderr.strip()}")
    if (w := cached()) is None:
        raise BuildError(
            f"pip download put no fitting wheel in {d}: {sorted(p.name for p in d.iterdir())}"
        )
    with zipfile.ZipFile(w) as z:  # a truncated download is not a wheel
        if z.testzip() is not None:
            raise BuildError(f"corrupt wheel {w}")
    return w


# ---------------------------------------------------------------------------------------------
# Archive


def package_files():
    """(archive name, absolute path) of the add-on package, sorted, symlinks followed."""
    out = []
    for dirpath, dirnames, filenames in os.walk(PACKAGE_DIR, followlinks=True):
        dirnames[:] = sorted(d for d in dirnames if d not in EXCLUDE_DIRS and not d.startswith("."))
        for f in filenames:
            if f.startswith(".") or f.endswith(EXCLUDE_SUFFIXES):
                continue
            path = Path(dirpath) / f
            rel = path.relative_to(PACKAGE_DIR).as_posix()
            if rel == MANIFEST_NAME:
                continue  # replaced by the generated manifest
            out.append((rel, path))
    return sorted(out)


def write_zip(path, entries, check=None):
    """entries: {archive name: bytes}. Deterministic: sorted names, fixed date and mode.
    Written to a temporary name; `check(temporary path)` may raise before it is moved in place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.stem + "-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with zipfile.ZipFile(tmp, "w") as z:
            for name in sorted(entries):
                info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
                info.create_system = 3  # Unix, so the mode below is honoured
                info.external_attr = 0o100644 << 16
                if name.endswith(".whl"):  # already compressed (as Blender's build does)
                    info.compress_type = zipfile.ZIP_STORED
                    z.writestr(info, entries[name])
                else:
                    info.compress_type = zipfile.ZIP_DEFLATED
                    z.writestr(info, entries[name], compresslevel=9)
        if check is not None:
            check(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def blender_validator():
    """Blender's own `extension validate` (bl_pkg/cli/blender_ext.py) from an installed `bpy`
    module in this interpreter, if any (found without importing bpy)."""
    try:
        spec = importlib.util.find_spec("bpy")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for loc in spec.submodule_search_locations:
        found = sorted(Path(loc).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if found:
            return found[-1]
    return None


def human(n):
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


# ---------------------------------------------------------------------------------------------


def platform_wheels(cache, platform, python_versions, log, wheel_specs=WHEELS):
    """(wheel paths, missing required [(project, pythons)], left-out optional projects) for one
    platform: the wheels of every required project and, if all of them have wheels here for every
    Python version, of every optional one."""
    got, missing, optional = [], [], []
    for project, version, required in wheel_specs:
        ws = {py: fetch_wheel(cache, platform, py, log, project, version) for py in python_versions}
        lacking = [py for py, w in ws.items() if w is None]
        if required:
            if lacking:
                missing.append((f"{project}=={version}", lacking))
            got += [w for w in ws.values() if w is not None]
        else:
            optional.append((f"{project}=={version}", ws, lacking))
    left_out = []
    if any(lacking for _name, _ws, lacking in optional):
        left_out = [(name, lacking) for name, _ws, lacking in optional]
    else:
        got += [w for _name, ws, _lacking in optional for w in ws.values()]
    return got, missing, left_out


def build(
    out,
    platforms,
    python_versions,
    single=False,
    no_wheels=False,
    lenient=False,
    cache=None,
    log=print,
    wheel_specs=WHEELS,
):
    """Build the package(s); returns [(zip path, platforms, {(platform, wheel name): path})].
    Strict manifest problems (see strict_manifest_problems) fail the build unless `lenient`."""
    text, data = read_manifest()
    strict_problems = strict_manifest_problems(data)
    if strict_problems and not lenient:
        raise BuildError(
            f"{MANIFEST}: "
            + "; ".join(strict_problems)
            + " (Blender's `extension build` rejects this too; --lenient builds "
            "anyway, installing from disk still works)"
        )
    pkg_id, version = data["id"], data["version"]
    files = {rel: p.read_bytes() for rel, p in package_files()}
    cache = Path(cache) if cache is not None else out / "wheels-cache"

    optional_left_out = {}  # platform -> [(optional project, pythons lacking)]
    if no_wheels:
        builds = [(out / f"{pkg_id}-{version}.zip", [], {})]
    else:
        wheels = {}
        for platform in platforms:
            got, missing, left_out = platform_wheels(
                cache, platform, python_versions, log, wheel_specs
            )
            for name, lacking in missing:
                log(
                    f"WARNING: no {name} wheel for {platform} on CPython "
                    f"{', '.join(lacking)}: {platform} left out"
                )
            if not missing:
                wheels[platform] = got
                if left_out:
                    optional_left_out[platform] = left_out
        if not wheels:
            raise BuildError(
                "no platform has the required wheels for every Python version; nothing built"
            )
        kept = [p for p in platforms if p in wheels]
        if single:
            merged = {(p, w.name): w for p in kept for w in wheels[p]}
            builds = [(out / f"{pkg_id}-{version}.zip", kept, merged)]
        else:
            builds = [
                (
                    out / f"{pkg_id}-{version}-{p.replace('-', '_')}.zip",
                    [p],
                    {(p, w.name): w for w in wheels[p]},
                )
                for p in kept
            ]

    validator = blender_validator()
    results = []
    for zip_path, plats, wheel_map in builds:
        wheel_paths = sorted({f"./wheels/{w.name}" for w in wheel_map.values()})
        manifest = generated_manifest(text, data, plats, wheel_paths)
        entries = dict(files)
        entries[MANIFEST_NAME] = manifest.encode("utf-8")
        for w in wheel_map.values():
            entries[f"wheels/{w.name}"] = w.read_bytes()
        check_manifest(tomllib.loads(manifest), set(entries))

        def blender_check(tmp, zip_path=zip_path):
            if validator is None:
                return
            r = subprocess.run(
                [sys.executable, str(validator), "validate", str(tmp)],
                capture_output=True,
                text=True,
            )
            if r.returncode != 0:
                msg = (
                    f"Blender's validator rejected {zip_path.name}:\n"
                    f"{(r.stdout + r.stderr).strip()}"
                )
                if not (lenient and strict_problems):
                    raise BuildError(msg)
                log("WARNING (--lenient): " + msg)

        write_zip(zip_path, entries, check=blender_check)
        results.append((zip_path, plats, wheel_map))

    for zip_path, plats, wheel_map in results:
        log(
            f"{zip_path}  {human(zip_path.stat().st_size)}  "
            f"(sha256 {hashlib.sha256(zip_path.read_bytes()).hexdigest()[:16]})"
        )
        for p in plats:
            ws = [w for (pp, _name), w in sorted(wheel_map.items()) if pp == p]
            total = sum(w.stat().st_size for w in ws)
            log(f"  {p}: wheels {human(total)}")
            for w in ws:
                log(f"    {w.name}  {human(w.stat().st_size)}")
            macos = {
                m.group(1)
                for w in ws
                if (m := re.search(r"macosx_(\d+)_\d+_", wheel_tags(w.name)[2]))
            }
            if macos and max(int(v) for v in macos) > 11:
                log(
                    f"    note: these wheels need macOS {max(int(v) for v in macos)}.0 or newer "
                    "(Blender 4.2 itself runs on macOS 11.2+)"
                )
            for name, lacking in optional_left_out.get(p, []):
                why = (
                    f"no wheel for CPython {', '.join(lacking)}"
                    if lacking
                    else "bundled only together with the other optional wheels"
                )
                log(f"    without {name} ({why}): the NumPy cut path runs there")
        if not plats:
            log("  no wheels: install embreex (and optionally numba) into Blender's Python by hand")
    for problem in strict_problems:
        log(f"WARNING (--lenient): {problem}")
    if validator is not None:
        log(f"checked with Blender's validator {validator.relative_to(validator.parents[5])}")
    else:
        log("(no bpy module in this Python: Blender's own validator not run)")
    return results


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "dist"), help="output directory (default: dist)")
    p.add_argument(
        "--platforms",
        default=",".join(DEFAULT_PLATFORMS),
        help=f"comma separated Blender platforms (default: "
        f"{','.join(DEFAULT_PLATFORMS)}; known: {','.join(sorted(PLATFORM_TAGS))})",
    )
    p.add_argument(
        "--python-versions",
        default=",".join(PYTHON_VERSIONS),
        help=f"CPython versions to bundle wheels for (default: {','.join(PYTHON_VERSIONS)})",
    )
    p.add_argument(
        "--single",
        action="store_true",
        help="one package for all platforms instead of one per platform",
    )
    p.add_argument(
        "--no-wheels",
        action="store_true",
        help="no wheels and no platforms: one package, embreex installed separately",
    )
    p.add_argument(
        "--cache", default=None, help="wheel download cache (default: <out>/wheels-cache)"
    )
    p.add_argument(
        "--lenient",
        action="store_true",
        help="build even if the manifest breaks Blender's strict rules (which only "
        "`extension build`/`validate` and extensions.blender.org enforce)",
    )
    args = p.parse_args(argv)
    platforms = [s.strip() for s in args.platforms.split(",") if s.strip()]
    pythons = [s.strip() for s in args.python_versions.split(",") if s.strip()]
    if unknown := [s for s in platforms if s not in PLATFORM_TAGS]:
        p.error(
            f"unknown platform(s) {', '.join(unknown)}; known: {', '.join(sorted(PLATFORM_TAGS))}"
        )
    if bad := [s for s in pythons if not re.fullmatch(r"3\.\d+", s)]:
        p.error(f"bad Python version(s) {', '.join(bad)}")
    if not platforms and not args.no_wheels:
        p.error("no platforms")
    try:
        build(
            Path(args.out).resolve(),
            platforms,
            pythons,
            single=args.single,
            no_wheels=args.no_wheels,
            lenient=args.lenient,
            cache=Path(args.cache).resolve() if args.cache else None,
        )
    except BuildError as e:
        print(f"build_extension: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
