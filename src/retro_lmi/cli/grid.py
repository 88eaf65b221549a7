"""The ``retro-lmi grid`` command: the paper's inverter network from a pandapower net
(:mod:`retro_lmi.grids`), validated against pandapower's AC power flow."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from .. import io as rio
from .common import (
    JsonOpt,
    _check_output,
    _errors,
    _fail,
    _first_line,
    _flag_words,
    _positive,
    _print_json,
)


def _pandapower_net(path: Path) -> Any:
    """A pandapower net read from the user's JSON file (one line and exit 2 if not)."""
    import pandapower as pp
    import pandas as pd

    try:
        pnet = pp.from_json(str(path))
    except Exception as exc:  # noqa: BLE001 - pandapower's reader fails in many ways
        # (AttributeError, KeyError, UserWarning raised as an error, ...) on a file that
        # is no pandapower net; no retro_lmi code runs inside this call
        _fail(f"{path}: not a pandapower JSON net ({type(exc).__name__}: "
              f"{_first_line(exc)})")
    needed = {"bus": ("name", "vn_kv"),
              "line": ("from_bus", "to_bus", "r_ohm_per_km", "x_ohm_per_km", "length_km"),
              "load": ("bus", "p_mw", "q_mvar"), "ext_grid": ("bus",)}
    for table, columns in needed.items():
        frame = pnet.get(table) if hasattr(pnet, "get") else None
        if not isinstance(frame, pd.DataFrame):
            _fail(f"{path}: not a pandapower JSON net (no {table!r} table)")
        missing = [c for c in columns if c not in frame.columns]
        if missing:
            _fail(f"{path}: not a pandapower JSON net (table {table!r} lacks "
                  f"{', '.join(missing)})")
    return pnet


@_errors()
def grid(
    source: Annotated[str, typer.Argument(help="'cigre-lv' (the paper's five-customer "
                                          "feeder) or a pandapower net saved as JSON.")],
    dg_buses: Annotated[str | None, typer.Option("--dg-buses", help="Comma-separated DG "
                                                 "bus names or indices (pandapower net).")
                        ] = None,
    dg_params: Annotated[Path | None, typer.Option(
        "--dg-params", help="CSV or JSON, one row per DG: bus, and optionally id, tau_s, "
        "kappa_var_per_v2 or rating_var, p_w, v_ref_v (per phase, SI).")] = None,
    dg_from_sgen: Annotated[bool, typer.Option(
        "--dg-from-sgen", help="Put the DGs at the in-service sgen buses.")] = False,
    root: Annotated[str | None, typer.Option(help="Hold this bus at a fixed voltage; "
                                             "what is above it (meshed or not) is left "
                                             "out, the feeder below it must be radial "
                                             "(default: model the path from the "
                                             "ext_grid, transformers included).")] = None,
    connections: Annotated[str | None, typer.Option(help="Comma-separated connection "
                                                    "buses, one per DG.")] = None,
    tau: Annotated[float, typer.Option(help="Inverter time constant (s).")] = 1.0,
    model: Annotated[str, typer.Option(help="ac (AC power flow linearised at the "
                                       "operating point) or lindistflow (the paper's).")
                     ] = "ac",
    asymmetric: Annotated[str, typer.Option(help="Asymmetric loads: refuse, or average "
                                            "(a balanced load with the sum of the "
                                            "phases).")] = "refuse",
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write the system "
                                                "(retro-lmi/system@1).")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Build the paper's inverter network from a pandapower net as saved, and validate it
    against pandapower's AC power flow."""
    try:
        import pandapower  # noqa: F401

        from ..grids import cigre_lv_five, feeder_from_pandapower, validate_against_runpp
        from ..grids.params import read_dg_params
    except ImportError:
        _fail("the grid command needs pandapower (pip install pandapower)")

    def _keys(text: str) -> list[str | int]:
        return [int(x) if x.strip().lstrip("-").isdigit() else x.strip()
                for x in text.split(",")]

    _positive(tau, "--tau")
    _check_output(output, "-o")
    if model not in ("ac", "lindistflow"):
        _fail(f"--model {model!r}: give ac or lindistflow")
    if asymmetric not in ("refuse", "average"):
        _fail(f"--asymmetric {asymmetric!r}: give refuse or average")
    if source == "cigre-lv":
        if dg_buses or connections or root or dg_params or dg_from_sgen:
            _fail("cigre-lv fixes its DG buses; --dg-buses/--dg-params/--dg-from-sgen/"
                  "--root/--connections are for pandapower nets")
        if model != "ac":
            _fail("cigre-lv is the paper's LinDistFlow model; --model is for pandapower "
                  "nets")
        import pandapower.networks as pn

        pnet = pn.create_cigre_network_lv()
        fm = cigre_lv_five(tau_s=tau)
    else:
        path = Path(source)
        if not path.is_file():
            _fail(f"{source}: no such file (give 'cigre-lv' or a pandapower JSON net)")
        given = sum(bool(x) for x in (dg_buses, dg_params, dg_from_sgen))
        if given == 0:
            _fail("give the DG buses: --dg-buses, --dg-params or --dg-from-sgen")
        if given > 1:
            _fail("give the DG buses once: --dg-buses, --dg-params or --dg-from-sgen")
        dgs = _keys(dg_buses) if dg_buses else None
        rows = read_dg_params(dg_params) if dg_params is not None else None
        n_dg = len(dgs) if dgs is not None else len(rows) if rows is not None else None
        conns = _keys(connections) if connections else None
        if conns is not None and n_dg is not None and len(conns) != n_dg:
            _fail(f"--connections {connections!r}: give one connection bus per DG bus "
                  f"({n_dg} DGs), found {len(conns)}")
        pnet = _pandapower_net(path)
        if root is None and len(pnet.ext_grid) == 0:
            _fail(f"{source}: the net has no ext_grid; give the substation bus with --root")
        fm = feeder_from_pandapower(
            pnet, dgs, root=_keys(root)[0] if root else None, connections=conns,
            tau_s=tau, name=path.stem, model=model, dg_from_sgen=dg_from_sgen,
            asymmetric=asymmetric, dg_params=rows)
    try:
        val = validate_against_runpp(fm, pnet)
    except pandapower.LoadflowNotConverged as exc:
        _fail(f"{source}: pandapower's power flow of the net did not converge "
              f"({_first_line(exc) or 'LoadflowNotConverged'}); the model cannot be checked")
    cert = fm.structural_certificate()
    if output is not None:
        rio.write_system(output, fm.network)
    summary = _grid_summary(fm, val, cert, output)
    if json_out:
        _print_json(summary)
        return
    _print_grid(fm, val, cert, output)


def _grid_summary(fm: Any, val: dict[str, Any], cert: dict[str, Any],
                  output: Path | None) -> dict[str, Any]:
    """The ``grid --json`` object (keys read by scripts: see the docs' CLI page)."""
    return {
        "system": fm.network.name, "N": fm.network.N, "model": fm.meta.get("model"),
        "root": fm.meta.get("root"), "root_held": fm.meta.get("root_held"),
        "customers": [{"id": c.id, "bus": c.bus, "connection": c.connection,
                       "parent": c.parent, "tau_s": c.tau_s,
                       "kappa_var_per_v2": c.kappa_var_per_v2, "rating_var": c.rating_var,
                       "p_w": c.p_w, "qc_var": c.qc_var,
                       "p_dg_w": fm.meta.get("p_dg_w", {}).get(c.id, 0.0),
                       "ports": fm.meta.get("ports", {}).get(c.id, [c.connection]),
                       "v_ref_v": c.v_ref_v} for c in fm.customers],
        "q_g_nominal_var": fm.q_g_nominal.tolist(),
        "v_nominal_v": fm.v_nominal.tolist(),
        "units": "per phase: V (phase), W, var; sensitivities V^2/var",
        "runpp_max_abs_diff_v": val["max_abs_diff_v"],
        "validation": {"per_dg": val["per_dg"],
                       "sensitivity_rel_error_fro": val["sensitivity_rel_error_fro"],
                       "max_abs_diff_v": val["max_abs_diff_v"],
                       "sensitivity_model": val["sensitivity_model"],
                       "sensitivity_runpp": val["sensitivity_runpp"],
                       "reference": val["reference"]},
        "warnings": list(fm.warnings),
        "structural_certificate": cert, "notes": fm.notes,
        "output": str(output) if output else None,
    }


def _print_grid(fm: Any, val: dict[str, Any], cert: dict[str, Any],
                output: Path | None) -> None:
    typer.echo(f"{fm.network.name}: {fm.network.N} customers with DG inverters "
               f"({fm.meta.get('model')} model)")
    for c, v, q in zip(fm.customers, fm.v_nominal, fm.q_g_nominal, strict=True):
        ports = fm.meta.get("ports", {}).get(c.id, [])
        more = f", children at {', '.join(ports)}" if len(ports) > 1 else ""
        typer.echo(f"  {c.id}: {c.bus} at {c.connection} (upstream {c.parent or 'supply'}"
                   f"{more}), nominal voltage {v:.2f} V, q_g {q:.1f} var (rating "
                   f"{c.rating_var:.1f})")
    typer.echo("  against pandapower runpp on the net as saved "
               "(d(v^2)/dq_g relative error per DG; voltage level):")
    for row in val["per_dg"]:
        typer.echo(f"    {row['id']}: {100 * row['sensitivity_rel_error']:.3g} %, "
                   f"{row['v_diff_v']:+.3f} V")
    typer.echo(f"    total (Frobenius): {100 * val['sensitivity_rel_error_fro']:.3g} %; "
               f"largest voltage difference {val['max_abs_diff_v']:.3f} V")
    if cert["holds"]:
        typer.echo("  structural certificate (radial LinDistFlow feeder): Assumption 1 holds")
    else:
        failed = [k for k, ok in cert["conditions"].items() if not ok]
        why = ("the argument needs the LinDistFlow model" if failed == ["LinDistFlow model"]
               else "fails: " + ", ".join(failed))
        typer.echo(f"  structural certificate: does not apply ({why}); "
                   "decide Assumption 1 with: retro-lmi check SYSTEM.json")
    for w in fm.warnings:  # the library's parameter names as this command's flags
        typer.echo(f"  warning: {_flag_words(w)}")
    for note in fm.notes:
        typer.echo(f"  note: {_flag_words(note)}")
    if output is not None:
        typer.echo(f"  system written to {output}; check it with: retro-lmi check {output}")

