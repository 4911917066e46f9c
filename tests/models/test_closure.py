"""The semi-empirical closure of the long-drum DEM campaign (jaxdrum._axial.closure, `jaxdrum predict`):
the linear form recomputed from closure.json with NumPy, gradients against central differences, vmap,
the range check (one-line InputError naming the input, value and range; exit 2 from the CLI)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdrum import InputError
from jaxdrum._axial.closure import (
    CLOSURE_INPUTS,
    CLOSURE_OUTPUTS,
    check_range,
    closure_data,
    predict,
    semi_empirical,
    validity_range,
)
from jaxdrum.cli import main

G = 9.81


def _inside(t: float) -> dict:
    """A point at fraction t of every input's range."""
    return {k: lo + t * (hi - lo) for k, (lo, hi) in validity_range().items()}


def test_closure_is_the_documented_linear_form():
    data = closure_data()
    assert data["terms"] == ["1", "omega/omega_c", "fill", "R/L", "d/R", "mu_w"]
    for t in (0.1, 0.5, 0.9):
        x = _inside(t)
        reg = np.array(
            [1.0, x["speed_fraction"], x["fill"], 1.0 / x["length_ratio"], x["diameter_ratio"], x["end_wall_friction"]]
        )
        out = semi_empirical(*(x[k] for k in CLOSURE_INPUTS))
        for q in CLOSURE_OUTPUTS:
            expect = float(np.dot(reg, data["outputs"][q]["coef"]))
            assert float(out[q]) == pytest.approx(expect, rel=1e-12, abs=1e-14)


def test_closure_gradients_match_central_differences_and_vmap():
    x0 = _inside(0.4)
    args = jnp.array([x0[k] for k in CLOSURE_INPUTS])
    for q in CLOSURE_OUTPUTS:
        g = jax.grad(lambda a: semi_empirical(*a)[q])(args)
        for i in range(len(args)):
            h = 1e-6 * max(1.0, abs(float(args[i])))
            up = float(semi_empirical(*args.at[i].add(h))[q])
            dn = float(semi_empirical(*args.at[i].add(-h))[q])
            assert float(g[i]) == pytest.approx((up - dn) / (2 * h), rel=1e-6, abs=1e-8)
    batch = jnp.stack([jnp.array([_inside(t)[k] for k in CLOSURE_INPUTS]) for t in (0.0, 0.3, 1.0)])
    vm = jax.vmap(lambda a: semi_empirical(*a))(batch)
    for j in range(3):
        one = semi_empirical(*batch[j])
        for q in CLOSURE_OUTPUTS:
            assert float(vm[q][j]) == pytest.approx(float(one[q]), rel=1e-14, abs=1e-15)


def _drum(x: dict, R: float = 0.05) -> dict:
    """A drum (SI) at the closure inputs x."""
    return dict(
        radius=R,
        length=x["length_ratio"] * R,
        speed=x["speed_fraction"] * math.sqrt(G / R),
        fill=x["fill"],
        particle_diameter=x["diameter_ratio"] * R,
        end_wall_friction=x["end_wall_friction"],
    )


def test_predict_inside_the_range_and_its_units():
    x = _inside(0.5)
    R = 0.05
    out = predict(**_drum(x, R), gravity=G)
    ref = semi_empirical(*(x[k] for k in CLOSURE_INPUTS))
    for q in CLOSURE_OUTPUTS:
        k = 1.0 if q == "angle" else R
        assert float(out[q]) == pytest.approx(float(ref[q]) * k, rel=1e-9)
        assert out[f"{q}_loo"] == pytest.approx(closure_data()["outputs"][q]["loo_rms"] * k)


@pytest.mark.parametrize("name", CLOSURE_INPUTS)
def test_outside_the_range_is_one_line_naming_input_value_and_range(name):
    lo, hi = validity_range()[name]
    x = _inside(0.5)
    x[name] = hi + max(0.5 * (hi - lo), 0.1 * abs(hi))  # (a range no case widened is one value)
    with pytest.raises(InputError) as err:
        check_range(x)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(name) and f"{hi:.4g}" in msg and f"{lo:.4g}" in msg
    x[name] = lo + 1e-3 * (hi - lo)  # inside
    check_range(x)


def _scene(tmp_path, x: dict, R: float = 0.05):
    d = _drum(x, R)
    text = f"""
[drum]
radius = {d["radius"]!r}
length = {d["length"]!r}
[material]
particle_diameter = {d["particle_diameter"]!r}
[operation]
fill = {d["fill"]!r}
speed = {d["speed"]!r}
[dem]
end_wall_friction = {d["end_wall_friction"]!r}
"""
    p = tmp_path / "drum.toml"
    p.write_text(text)
    return p


def test_cli_predict_and_its_range_error(tmp_path, capsys):
    x = _inside(0.5)
    assert main(["predict", str(_scene(tmp_path, x))]) == 0
    out = capsys.readouterr().out
    assert all(f"{q}:" in out for q in CLOSURE_OUTPUTS) and "leave-one-case-out" in out
    lo, hi = validity_range()["fill"]
    x["fill"] = min(0.95, hi + max(0.3 * (hi - lo), 0.05))
    assert main(["predict", str(_scene(tmp_path, x))]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "fill" in cap.err and "range" in cap.err
