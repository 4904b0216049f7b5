"""The named memory layout (:class:`auv_drake.control.memory.MemoryLayout`): packing, named access,
and the flat layouts of the controllers (order and size are the Drake discrete states')."""

from __future__ import annotations

import numpy as np
import pytest

from auv_drake.control.baselines.ilos_pid import MEMORY as ILOS_MEMORY
from auv_drake.control.estimation.current_estimator import MEMORY as ESTIMATOR_MEMORY
from auv_drake.control.memory import MemoryLayout
from auv_drake.control.tube.trigger import EventTrigger


def test_pack_get_view_set_round_trip() -> None:
    layout = MemoryLayout([("v", 3), ("plan", (2, 3)), ("flag", ())])
    assert layout.size == 10 and layout.names == ("v", "plan", "flag")
    assert layout.slice("plan") == slice(3, 9) and layout.shape("flag") == ()
    plan = np.arange(6.0).reshape(2, 3)
    memory = layout.pack(v=[1.0, 2.0, 3.0], plan=plan, flag=1.0)
    np.testing.assert_array_equal(memory, np.concatenate([[1.0, 2.0, 3.0], plan.reshape(-1), [1.0]]))
    got = layout.get(memory, "plan")
    np.testing.assert_array_equal(got, plan)
    got[0, 0] = 99.0  # a copy
    assert memory[3] == 0.0
    assert layout.get(memory, "flag") == 1.0 and isinstance(layout.get(memory, "flag"), float)
    layout.view(memory, "plan")[1, 2] = -1.0  # a view
    assert memory[8] == -1.0
    layout.set(memory, "v", 0.5)
    np.testing.assert_array_equal(layout.get(memory, "v"), [0.5, 0.5, 0.5])
    assert set(layout.unpack(memory)) == {"v", "plan", "flag"}
    assert "plan" in layout and "x" not in layout


def test_errors_are_named() -> None:
    layout = MemoryLayout([("a", 2), ("b", ())])
    with pytest.raises(ValueError, match="missing fields \\['b'\\]"):
        layout.pack(a=[1.0, 2.0])
    with pytest.raises(ValueError, match="'a' takes 2 numbers, got 3"):
        layout.pack(a=[1.0, 2.0, 3.0], b=0.0)
    with pytest.raises(ValueError, match="'a' takes 2 numbers"):
        layout.set(layout.zeros(), "a", [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="expected 3 numbers"):
        layout.check(np.zeros(4))
    with pytest.raises(ValueError, match="given twice"):
        MemoryLayout([("a", 1), ("a", 2)])


def test_fixed_layouts_keep_their_flat_order() -> None:
    """The flat vectors are Drake discrete states: the fields stay where they always were."""
    assert ILOS_MEMORY.size == 10 and ILOS_MEMORY.slice("actuation") == slice(7, 10)
    assert ILOS_MEMORY.slice("has_previous") == slice(6, 7)
    assert ESTIMATOR_MEMORY.size == 219
    assert [ESTIMATOR_MEMORY.slice(n).start for n in ("P", "previous_pose", "steps")] == [14, 210, 218]
    assert EventTrigger.MEMORY_FIELDS == ("u_sd_prev", "has_prev", "engaged")


def test_pack_names_the_field_of_a_wrong_shape() -> None:
    layout = MemoryLayout([("a", 2), ("b", ()), ("c", (2, 2))])
    np.testing.assert_array_equal(layout.pack(a=[1.0, 2.0], b=3.0, c=np.arange(4.0)), [1, 2, 3, 0, 1, 2, 3])
    with pytest.raises(ValueError, match="'a' is a vector, got shape \\(1, 2\\)"):
        layout.pack(a=[[1.0, 2.0]], b=3.0, c=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="'a' takes 2 numbers, got 1"):
        layout.pack(a=1.0, b=3.0, c=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="unknown fields \\['d'\\]"):
        layout.pack(a=[1.0, 2.0], b=3.0, c=np.zeros((2, 2)), d=0.0)
