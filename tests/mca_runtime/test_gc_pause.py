import gc

import pytest

from mca_runtime.gc_pause import paused_gc


@pytest.fixture
def gc_state():
    before = gc.isenabled()
    yield
    if before:
        gc.enable()
    else:
        gc.disable()


def test_collection_is_paused_inside_and_the_previous_setting_restored(gc_state):
    gc.enable()
    with paused_gc():
        assert not gc.isenabled()
    assert gc.isenabled()
    with pytest.raises(KeyError), paused_gc():  # restored on an exception too
        raise KeyError("x")
    assert gc.isenabled()
    gc.disable()
    with paused_gc():
        assert not gc.isenabled()
    assert not gc.isenabled()  # a collector switched off before stays off


def test_explicit_collections_still_work_inside(gc_state):
    class Node:
        pass

    with paused_gc():
        a, b = Node(), Node()
        a.other, b.other = b, a  # a reference cycle only the collector frees
        del a, b
        assert gc.collect() >= 2
