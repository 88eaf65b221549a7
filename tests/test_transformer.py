"""The two-winding transformer model in closed form, against pandapower.

One-line net: ext_grid (20 kV) - transformer from parameters (no iron losses, no
magnetising current, tap on the HV side) - LV bus with a load P + jQ. Closed form per
phase (wye, referred to the LV side), tap changer of type "Ratio" (pandapower 3 applies
``tap_pos`` only for a tap changer type; without one the ratio is vn_hv / vn_lv):

    Z = vk/100 * vn_lv^2 / sn,  R = vkr/100 * vn_lv^2 / sn,  X = sqrt(Z^2 - R^2)
    (both divided by ``parallel``),  n = vn_hv (1 + (tap_pos - tap_neutral) step/100) / vn_lv

and the LV phase voltage is the larger root of the two-bus power flow
``|V2|^4 + (2 (R P + X Q) - |V1/n|^2) |V2|^2 + (R^2 + X^2)(P^2 + Q^2) = 0``.
The closed form is first checked against ``pandapower.runpp``, then
``retro_lmi.grids.transformer_lv_impedance`` against the closed form.
"""

from __future__ import annotations

import math
import warnings

import pytest
from numpy.testing import assert_allclose

pp = pytest.importorskip("pandapower")
pn = pytest.importorskip("pandapower.networks")

VN_HV, VN_LV = 20.0, 0.4

# (sn_mva, vk_percent, vkr_percent, tap_pos, tap_neutral, parallel, p_mw, q_mvar, vm_ext)
CASES = {
    "tap+2": (0.4, 6.0, 1.425, 2, 0, 1, 0.20, 0.06, 1.0),
    "tap-1": (0.25, 4.0, 1.2, -1, 0, 1, 0.12, 0.03, 1.02),
    "tap0": (0.63, 4.0, 1.0794, 0, 0, 1, 0.35, 0.10, 1.0),
    "parallel2-tap+2": (0.25, 4.0, 1.2, 2, 0, 2, 0.30, 0.10, 1.0),
    "parallel2-tap-1-capacitive": (0.16, 4.0, 0.96, -1, 0, 2, 0.25, -0.02, 0.98),
    "tap_neutral1-tap+3": (0.4, 6.0, 1.425, 3, 1, 1, 0.25, 0.05, 1.0),
}


def _net(sn, vk, vkr, tap_pos, tap_neutral, parallel, p_mw, q_mvar, vm_ext,
         changer="Ratio"):
    net = pp.create_empty_network()
    hv = pp.create_bus(net, VN_HV, name="HV")
    lv = pp.create_bus(net, VN_LV, name="LV")
    pp.create_ext_grid(net, hv, vm_pu=vm_ext)
    pp.create_transformer_from_parameters(
        net, hv, lv, sn_mva=sn, vn_hv_kv=VN_HV, vn_lv_kv=VN_LV, vkr_percent=vkr,
        vk_percent=vk, pfe_kw=0.0, i0_percent=0.0, tap_side="hv", tap_neutral=tap_neutral,
        tap_min=-5, tap_max=5, tap_step_percent=2.5, tap_pos=tap_pos, parallel=parallel,
        tap_changer_type=changer, name="T")
    pp.create_load(net, lv, p_mw=p_mw, q_mvar=q_mvar)
    return net, lv


def _closed_form(sn, vk, vkr, tap_pos, tap_neutral, parallel, p_mw, q_mvar, vm_ext):
    z = vk / 100 * VN_LV**2 / sn / parallel  # ohm (kV^2 / MVA)
    r = vkr / 100 * VN_LV**2 / sn / parallel
    x = math.sqrt(z**2 - r**2)
    n = VN_HV * (1 + (tap_pos - tap_neutral) * 2.5 / 100) / VN_LV
    v1 = vm_ext * 1000 * VN_HV / math.sqrt(3) / n  # HV phase voltage referred to LV
    P, Q = 1e6 * p_mw / 3, 1e6 * q_mvar / 3  # per phase
    b = v1**2 - 2 * (r * P + x * Q)
    c = (r**2 + x**2) * (P**2 + Q**2)
    v2 = math.sqrt((b + math.sqrt(b * b - 4 * c)) / 2)
    return {"r_ohm": r, "x_ohm": x, "ratio": n,
            "vm_lv_pu": v2 / (1000 * VN_LV / math.sqrt(3))}


@pytest.mark.parametrize("case", list(CASES))
def test_closed_form_matches_runpp(case):
    """The closed form is pandapower's own transformer model (validates the reference)."""
    args = CASES[case]
    net, lv = _net(*args)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pp.runpp(net, tolerance_mva=1e-12, numba=False)
    cf = _closed_form(*args)
    assert_allclose(float(net.res_bus.vm_pu[lv]), cf["vm_lv_pu"], rtol=1e-6)
    # the voltage drop is not negligible: the comparison means something
    assert abs(cf["vm_lv_pu"] - args[-1] * VN_HV / VN_LV / cf["ratio"]) > 1e-3


@pytest.mark.parametrize("case", list(CASES))
def test_transformer_lv_impedance(case):
    from retro_lmi.grids import transformer_lv_impedance

    args = CASES[case]
    net, _ = _net(*args)
    got = transformer_lv_impedance(net, 0)
    cf = _closed_form(*args)
    for key in ("r_ohm", "x_ohm", "ratio"):
        assert_allclose(float(got[key]), cf[key], rtol=1e-9, err_msg=f"{case}: {key}")


def test_transformer_lv_impedance_without_tap_changer():
    """Kerber Landnetz's transformer has no tap changer (tap fields NaN): ratio = 10/0.4."""
    from retro_lmi.grids import transformer_lv_impedance

    net = pn.create_kerber_landnetz_freileitung_1()
    t = net.trafo.loc[0]
    got = transformer_lv_impedance(net, 0)
    zb = float(t.vn_lv_kv) ** 2 / float(t.sn_mva)
    r = float(t.vkr_percent) / 100 * zb
    z = float(t.vk_percent) / 100 * zb
    assert_allclose(float(got["r_ohm"]), r, rtol=1e-9)
    assert_allclose(float(got["x_ohm"]), math.sqrt(z * z - r * r), rtol=1e-9)
    assert_allclose(float(got["ratio"]), float(t.vn_hv_kv) / float(t.vn_lv_kv), rtol=1e-12)


def test_tap_position_without_changer_type_is_ignored_as_pandapower_does():
    """pandapower 3 ignores tap_pos when the trafo has no tap_changer_type (its own
    power flow uses n = vn_hv / vn_lv); the model follows pandapower's power flow."""
    from retro_lmi.grids import transformer_lv_impedance

    args = CASES["tap+2"]
    net, lv = _net(*args, changer=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pp.runpp(net, tolerance_mva=1e-12, numba=False)
    untapped = (*args[:3], 0, 0, *args[5:])
    cf = _closed_form(*untapped)
    assert_allclose(float(net.res_bus.vm_pu[lv]), cf["vm_lv_pu"], rtol=1e-6)
    got = transformer_lv_impedance(net, 0)
    for key in ("r_ohm", "x_ohm", "ratio"):
        assert_allclose(float(got[key]), cf[key], rtol=1e-9, err_msg=key)
