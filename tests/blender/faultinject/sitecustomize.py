"""Fault injection for the command-line fault tests (tests/blender/test_faults.py) and the fault
table (benchmarks/faults.py): never part of the add-on.

Put this folder on PYTHONPATH and set LIGHTCUTS_TEST_FAULT; Python imports `sitecustomize` at
start-up in every process (the CLI and its supervised Blender child), and this one patches the
core's render() — before the engine imports it — so the fault happens inside a real render:

  raise:<Name>[:<tile>]  raise the builtin exception <Name> from on_tile at tile <tile> (1)
  segv:render            SIGSEGV inside the render (after the first tile)
  segv:exit              SIGSEGV at interpreter exit, after everything was written (bpy 4.2's
                         exit-time crash, on demand)
  pause[:<tile>]         at tile <tile>, write this process's pid to $LIGHTCUTS_TEST_MARKER and
                         sleep (the test then sends a signal)
  pause:written          the same, once Blender has written the EXR (temporary files exist)
  gate                   after the last tile, write the marker and wait until the file
                         $LIGHTCUTS_TEST_MARKER.go exists (two renders finish together)
"""

import os

# Only in the supervised Blender process (the supervisor sets LIGHTCUTS_WORKER for it).
FAULT = os.environ.get("LIGHTCUTS_TEST_FAULT", "") if os.environ.get("LIGHTCUTS_WORKER") else ""


def _marker():
    path = os.environ["LIGHTCUTS_TEST_MARKER"]
    with open(path + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.replace(path + ".tmp", path)
    return path


def _sleep_forever():
    import time

    for _ in range(600):
        time.sleep(0.1)


def _install():
    import builtins
    import signal

    kind, _, arg = FAULT.partition(":")
    if kind == "segv" and arg == "exit":
        import atexit

        # Registered first, so it runs last: after bpy's own exit handlers.
        atexit.register(lambda: os.kill(os.getpid(), signal.SIGSEGV))
        return
    if kind == "pause" and arg == "written":
        import lightcuts_engine.cli as cli

        original_run = cli._run_engine

        def run_then_pause(*a, **k):
            stats = original_run(*a, **k)
            operator_args = k.get("operator_args", a[3] if len(a) > 3 else None) or {}
            if operator_args.get("write_still"):
                _marker()
                _sleep_forever()
            return stats

        cli._run_engine = run_then_pause
        return

    import lightcuts_engine.core.render as core_render

    original = core_render.render

    def faulty_render(scene, settings=None, on_tile=None, should_stop=None, **kwargs):
        def hooked(done, total, tile, images, stats):
            if on_tile is not None:
                on_tile(done, total, tile, images, stats)
            name, _, at = arg.partition(":")
            if kind == "raise" and done == int(at or 1):
                raise getattr(builtins, name)(f"injected {name} at tile {done}")
            if kind == "segv" and arg == "render":
                os.kill(os.getpid(), signal.SIGSEGV)
            if kind == "pause" and done == int(arg or 1):
                _marker()
                _sleep_forever()
            if kind == "gate" and done == total:
                path = _marker()
                import time

                while not os.path.exists(path + ".go"):
                    time.sleep(0.05)

        return original(scene, settings, on_tile=hooked, should_stop=should_stop, **kwargs)

    core_render.render = faulty_render


if FAULT:
    _install()
