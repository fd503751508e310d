"""`cugro pump-turbine calibrate`: the blow-out plant against Table 6 of the thesis (seed 002)."""

from __future__ import annotations

import argparse

NAME = "pump-turbine"
HELP = "the pump-turbine blow-out plant (seed 002): calibrate the model against the thesis's Table 6"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    cal = sub.add_parser("calibrate", help="find the best hysteresis and PID controllers and print the three "
                         "returns (last line: one JSON object)")
    cal.add_argument("--fit", action="store_true", help="search the model's free constants again from the defaults")
    cal.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                     help="a plant parameter, e.g. --set guide_vane=0.014 (repeatable)")


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import sys

    from cugro_ros.core.pump_turbine.calibration import FREE, TARGETS, TOLERANCE, calibrate, fit
    from cugro_ros.core.pump_turbine.plant import PlantError, PlantParams

    try:
        changes = {}
        for item in args.overrides:
            name, sep, value = item.partition("=")
            if not sep or name not in PlantParams.__dataclass_fields__:
                raise PlantError(f"--set {item!r}: expected NAME=VALUE with NAME one of "
                                 f"{sorted(PlantParams.__dataclass_fields__)}")
            try:
                changes[name] = type(getattr(PlantParams(), name))(value)
            except ValueError:
                raise PlantError(f"--set {item!r}: {value!r} is not a number") from None
        params = PlantParams().replace(**changes)
    except PlantError as exc:
        print(f"cugro pump-turbine: {exc}", file=sys.stderr)
        return 2
    if args.fit:
        params = fit(params, log=lambda text: print(f"  fit {text}", flush=True))
    result = calibrate(params)
    print("plant constants: " + ", ".join(f"{n}={getattr(params, n):.6g}" for n in FREE) +
          f" (guide_vane={params.guide_vane} m, sample_time={params.sample_time} s)")
    print(f"best hysteresis: on at h >= {result['hysteresis'].on:.4f} m, off at h <= {result['hysteresis'].off:.4f} m")
    pid = result["pid"]
    print(f"best PID: setpoint {pid.setpoint:.4f} m, kp {pid.kp:.4g}, ki {pid.ki:.4g}, kd {pid.kd:.4g}")
    for key, target in TARGETS.items():
        value = result["returns"][key]
        print(f"{key:18s} {value:9.2f}  (thesis {target:7.2f}, {100 * result['relative_errors'][key]:.2f} % off)")
    ok = all(e <= TOLERANCE for e in result["relative_errors"].values())
    print(f"within {100 * TOLERANCE:.0f} %: {'yes' if ok else 'NO'}; plant {dataclasses.asdict(params)}")
    print(json.dumps({k: round(v, 4) for k, v in result["returns"].items()}))
    return 0
