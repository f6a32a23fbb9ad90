import pytest

bpy = pytest.importorskip("bpy")


@pytest.fixture(scope="session")
def addon():
    import lightcuts_engine

    lightcuts_engine.register()
    yield lightcuts_engine
    lightcuts_engine.unregister()


@pytest.fixture
def empty_scene(addon):
    from lightcuts_engine import scenes

    return scenes.empty_scene()
