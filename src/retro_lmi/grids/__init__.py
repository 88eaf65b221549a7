"""Power distribution grids: the paper's inverter-based voltage control on radial
feeders, from pandapower nets as they are saved (supply, transformers, switches, other
generation); LinDistFlow or the AC power flow linearised at the operating point; the
CIGRE LV benchmark as default."""

from __future__ import annotations

from .lindistflow import Customer as Customer
from .lindistflow import FeederModel as FeederModel
from .lindistflow import build_feeder_model as build_feeder_model
from .lindistflow import sweep_voltages as sweep_voltages
from .operation import transformer_lv_impedance as transformer_lv_impedance
from .pandapower_net import cigre_lv_five as cigre_lv_five
from .pandapower_net import feeder_from_pandapower as feeder_from_pandapower
from .params import read_dg_params as read_dg_params
from .validate import validate_against_runpp as validate_against_runpp
