"""Example 2's landscape recording: infinite-cost cells are masked, never drawn as a value."""

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from rerun.chunk import RrdReader

from hybridpg_mj.record import landscape_recording, read_properties
from hybridpg_mj.record.landscape import masked_rgba


@dataclass(frozen=True)
class _Config:
    n_grid: int = 6


def _result() -> SimpleNamespace:
    k1, k2 = np.linspace(-1, 1, 6), np.linspace(0, 2, 5)
    G1, G2 = np.meshgrid(k1, k2, indexing="ij")
    costs = 10.0 ** (1 + G1**2 + G2)  # log10 C = 1 + K1^2 + K2 (finite cells)
    costs[G1 + G2 > 1.5] = np.inf
    limit_sq = np.where(np.isfinite(costs), 1e-3 * costs, np.inf)
    return SimpleNamespace(k1=k1, k2=k2, costs=costs, limit_sq=limit_sq,
                           k_lin=np.array([[0.0, 0.5]]), k_star=np.array([[0.2, 0.0]]),
                           config=_Config())


def _static(path, entity: str, column: str):
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                return batch.column(column).to_pylist()[0]
    raise KeyError(entity)


def test_infinite_cost_cells_are_transparent_and_nan(tmp_path):
    r = _result()
    path = tmp_path / "ex2.rrd"
    landscape_recording(2, r, {"c_lin": 1.0}, path)
    infinite = ~np.isfinite(r.costs).T[::-1]  # image layout: rows K2 (top = largest), cols K1
    assert infinite.any() and (~infinite).any()
    H, W = infinite.shape
    rgba = np.array(_static(path, "/landscape/log_cost", "Image:buffer"), dtype=np.uint8)
    rgba = rgba.reshape(H, W, 4)
    assert np.all(rgba[infinite] == 0)            # fully transparent, no colour
    assert np.all(rgba[~infinite][:, 3] == 255)   # every finite cell is drawn, opaque
    tensor = _static(path, "/landscape/log_cost/values", "Tensor:data")
    assert tensor[0]["shape"] == [H, W]
    values = np.array(tensor[0]["buffer"], dtype=np.float32).reshape(H, W)
    assert np.all(np.isnan(values[infinite]))
    np.testing.assert_allclose(values[~infinite], np.log10(r.costs.T[::-1][~infinite]),
                               rtol=1e-6)
    # the same mask on Figure 5's map
    lim = np.array(_static(path, "/landscape/limit_state", "Image:buffer"), dtype=np.uint8)
    assert np.all(lim.reshape(H, W, 4)[infinite] == 0)
    [legend] = _static(path, "/landscape/legend", "TextDocument:text")
    assert "transparent = infinite cost" in legend
    assert read_properties(path)["config"] == {"experiment": "landscape", "example": 2,
                                               "config": {"n_grid": 6}}


def test_masked_rgba_maps_the_finite_range():
    rgba, lo, hi = masked_rgba(np.array([[1.0, np.nan], [3.0, np.inf]]))
    assert (lo, hi) == (1.0, 3.0)
    assert rgba[0, 1].tolist() == [0, 0, 0, 0] and rgba[1, 1].tolist() == [0, 0, 0, 0]
    assert rgba[0, 0, 3] == 255 and rgba[1, 0, 3] == 255
    assert rgba[0, 0].tolist() != rgba[1, 0].tolist()


def test_example1_curve_leaves_out_infinite_costs(tmp_path):
    k = np.linspace(0.0, 2.0, 9)
    costs = np.where(k < 1.6, 5.0 + (k - 0.8) ** 2, np.inf)
    r = SimpleNamespace(k_grid=k, costs=costs, minima=np.array([4]), k_lin=0.5,
                        c_lin=float(5.0 + 0.09), k_star=0.8, c_star=5.0, config=_Config())
    path = tmp_path / "ex1.rrd"
    landscape_recording(1, r, {}, path)
    strip = np.array(_static(path, "/landscape/cost", "LineStrips2D:strips")[0])
    np.testing.assert_allclose(strip[:, 0], k[np.isfinite(costs)])
    assert np.all(np.isfinite(strip))
