"""``followme demo`` and ``followme run``: serve the live UI and drive the chair from a browser."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from app.cli.common import (
    EXIT_OK,
    BadInputError,
    add_serve_arguments,
    non_negative_int,
    positive_float,
    serve_until_stopped,
)


def _common(p: argparse.ArgumentParser) -> None:
    add_serve_arguments(p)
    p.add_argument(
        "--sessions",
        type=Path,
        default=Path("sessions"),
        metavar="DIR",
        help="where recorded sessions go (default ./sessions)",
    )
    p.add_argument("--policy", type=Path, default=None, metavar="CKPT", help="load this policy at start")
    p.add_argument(
        "--policies",
        type=Path,
        default=Path("policies"),
        metavar="DIR",
        help="where retrained policies are kept (default ./policies)",
    )
    p.add_argument("--scenario", default="random", help="the simulated leader's path (default random)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="the simulation's seed")
    p.add_argument(
        "--operator",
        choices=("browser", "simulated"),
        default="browser",
        help="simulated: with nobody holding the deadman the simulator's operator drives like the "
        "demonstrator, and takes over from a policy that errs (default: browser)",
    )
    p.add_argument(
        "--practice",
        action="store_true",
        help='start with "Practice recoveries" on: in manual and shadow the chair drifts a little while '
        "you drive (inside the safety limits), so the demonstrations show how to recover",
    )


def add_parsers(sub: Any) -> None:
    """Add ``demo`` and ``run`` to the ``followme`` subparsers."""
    demo = sub.add_parser(
        "demo",
        help="the simulator's radios and chair, driven from your browser (start here)",
        description="Serve the live UI over the simulator: a leader walks, you drive the chair from the "
        "browser (keys, touch joystick or gamepad), record sessions, try policies. Ctrl-C stops.",
    )
    _common(demo)
    run = sub.add_parser(
        "run",
        help="serve the live UI over real or simulated radios and base",
        description="Serve the live UI with the given radios and base. --config FILE names the chair's "
        "serial radios and motor controller (docs/hardware.md); --uwb sim --base none runs the UI and "
        "recording with no chair attached.",
    )
    _common(run)
    run.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="the chair's hardware (TOML: radio ports, formats and mounts, the motor controller); "
        "implies --uwb serial and, with a [base] table, --base serial",
    )
    run.add_argument("--uwb", default=None, help="sim or serial (default: serial with --config, else sim)")
    run.add_argument("--base", default=None, help="sim, serial or none (default: from --config, else sim)")
    run.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help="stop after this long (default: until Ctrl-C)",
    )


def _ports(args: argparse.Namespace, hardware: Path | None) -> tuple[str, str]:
    """``--uwb`` and ``--base`` as given, or what the hardware file implies."""
    uwb, base = getattr(args, "uwb", None), getattr(args, "base", None)
    if hardware is None:
        return uwb or "sim", base or "sim"
    if base is None and uwb == "sim":
        return "sim", "sim"  # the simulator with the file's mounts ignored: never the real motors
    if base is None:
        from app.devices.config import HardwareConfigError, load_hardware_config

        try:
            base = "serial" if load_hardware_config(hardware).base is not None else "none"
        except HardwareConfigError as exc:
            raise BadInputError(str(exc)) from None
    return uwb or "serial", base


def cmd_live(args: argparse.Namespace) -> int:
    from app.core.runtime import LiveConfig, LiveRuntime
    from app.ui.server import LiveUI, UiConfig

    hardware = getattr(args, "config", None)
    uwb, base = _ports(args, hardware)
    try:
        config = LiveConfig(
            uwb=uwb,
            base=base,
            hardware=hardware,
            scenario=args.scenario,
            seed=args.seed,
            sessions=args.sessions,
            policies=args.policies,
            policy=args.policy,
            operator=args.operator,
            practice=args.practice,
        )
    except ValueError as exc:
        raise BadInputError(str(exc)) from None
    try:
        runtime = LiveRuntime(config)
    except ValueError as exc:  # a bad scenario, a bad hardware file
        raise BadInputError(str(exc)) from None
    ui = LiveUI(runtime, UiConfig(host=args.host, port=args.port, token=args.token))
    try:
        ui.start()
    except OSError as exc:
        runtime.close()
        raise BadInputError(f"cannot serve on {args.host}:{args.port}: {exc.strerror or exc}") from None
    runtime.start()
    print(f"followme UI: {ui.url}", flush=True)
    print(f"teleop page (phone): {ui.gateway.url('/teleop.html')}", flush=True)
    if ui.token:
        print("anyone with this address can drive: share it only with the operators", file=sys.stderr)
    try:
        serve_until_stopped(getattr(args, "duration", None))
    finally:
        session = runtime.recording.stop()
        if session is not None:
            print(f"saved {session.path}", file=sys.stderr)
        ui.close()
        runtime.close()
    return EXIT_OK


__all__ = ["add_parsers", "cmd_live"]
