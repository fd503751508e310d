"""Min-max normaliser: [-1, 1] range, round trip, constant dimensions, numpy/torch, dict storage."""

import json

import numpy as np
import pytest
import torch

from cugro_ros.core.normalize import MinMaxNormalizer


def data():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, 4)) * [1.0, 10.0, 0.1, 1.0] + [0.0, 5.0, -3.0, 0.0]
    x[:, 3] = 2.5  # a constant dimension
    return x


def test_fit_maps_to_unit_interval_and_round_trips():
    x = data()
    n = MinMaxNormalizer().fit(x)
    y = n.normalize(x)
    assert np.allclose(y[:, :3].min(0), -1) and np.allclose(y[:, :3].max(0), 1)
    assert np.allclose(n.denormalize(y), x)
    assert n.constant_dims == [3] and n.dim == 4


def test_constant_dimension_maps_to_zero_without_division_by_zero():
    n = MinMaxNormalizer().fit(data())
    y = n.normalize(data())
    assert np.all(np.isfinite(y)) and np.allclose(y[:, 3], 0.0)
    assert np.allclose(n.denormalize(np.zeros((2, 4)))[:, 3], 2.5)
    assert n.normalize(np.array([0.0, 5.0, -3.0, 3.5]))[3] == pytest.approx(1.0)  # off the constant: raw offset


def test_torch_tensors_keep_dtype_and_match_numpy():
    x = data()
    n = MinMaxNormalizer().fit(torch.as_tensor(x))
    t = torch.as_tensor(x, dtype=torch.float32)
    y = n.normalize(t)
    assert isinstance(y, torch.Tensor) and y.dtype == torch.float32
    assert np.allclose(y.numpy(), n.normalize(x), atol=1e-5)
    assert torch.allclose(n.denormalize(y), t, atol=1e-4)


def test_dict_round_trip_through_json():
    n = MinMaxNormalizer().fit(data())
    d = json.loads(json.dumps(n.to_dict()))
    assert isinstance(d["low"], list) and all(isinstance(v, float) for v in d["low"])
    m = MinMaxNormalizer.from_dict(d)
    assert np.array_equal(m.normalize(data()), n.normalize(data()))


def test_errors_name_the_problem():
    with pytest.raises(RuntimeError, match="before fit"):
        MinMaxNormalizer().normalize(np.zeros((1, 2)))
    n = MinMaxNormalizer().fit(data())
    with pytest.raises(ValueError, match="last dimension 3"):
        n.normalize(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="missing field 'high'"):
        MinMaxNormalizer.from_dict({"low": [0.0]})
    with pytest.raises(ValueError, match="'low' must be a list"):
        MinMaxNormalizer.from_dict({"low": "abc", "high": [1.0]})
    with pytest.raises(ValueError, match="high < low"):
        MinMaxNormalizer.from_dict({"low": [1.0], "high": [0.0]})
    with pytest.raises(ValueError, match="non-finite"):
        MinMaxNormalizer().fit(np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match="non-empty"):
        MinMaxNormalizer().fit(np.zeros((0, 2)))
