"""The numpy-only unpickler loads array dicts and refuses any other global."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from tomato_nerf.metrics.safe_pickle import numpy_only_loads


class _RunsShell:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class _CallsEval:
    def __reduce__(self):
        return (eval, ("1 + 1",))


@pytest.mark.parametrize("protocol", [3, 4])
def test_loads_nested_dict_of_arrays(protocol):
    params = {"AlexNet_0": {"Conv_0": {"kernel": np.arange(24, dtype=np.float32).reshape(2, 3, 4, 1),
                                       "bias": np.ones(3, dtype=np.float32)}}, "n": [1, 2.5, "x"]}
    loaded = numpy_only_loads(pickle.dumps(params, protocol=protocol))
    np.testing.assert_array_equal(loaded["AlexNet_0"]["Conv_0"]["kernel"], params["AlexNet_0"]["Conv_0"]["kernel"])
    assert loaded["AlexNet_0"]["Conv_0"]["kernel"].dtype == np.float32
    assert loaded["n"] == [1, 2.5, "x"]


def test_refuses_os_system_without_running_it(tmp_path):
    marker = tmp_path / "pwned"
    payload = pickle.dumps({"kernel": _RunsShell(marker)}, protocol=3)
    assert b"system" in payload
    with pytest.raises(pickle.UnpicklingError, match="system"):
        numpy_only_loads(payload)
    assert not marker.exists()


def test_refuses_builtins_eval():
    with pytest.raises(pickle.UnpicklingError, match="eval"):
        numpy_only_loads(pickle.dumps(_CallsEval(), protocol=2))
