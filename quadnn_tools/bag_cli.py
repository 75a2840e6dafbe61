"""``quadnn replay | plot | metrics | bag``: the command-line tools over recorded bags.

- ``quadnn replay BAG --check [--set KEY=VALUE ...] [--params FILE] [--atol A] [--rtol R]``:
  recompute every recorded command and compare (:func:`quadnn_tools.replay.check_bag`); exit 0
  pass, 1 mismatch (the report names the first differing message).
- ``quadnn replay BAG [--rate R] [--topics T ...] [--clock] [--wait S]``: publish the bag over
  DDS with its timing (:func:`quadnn_ros.playback.play_bag`, handed in by the ``quadnn``
  console script of the ROS layer).
- ``quadnn plot BAG --out FIG.png``: the paper's Fig. 5
  (:func:`quadnn_tools.flight_bag.plot_fig5`).
- ``quadnn metrics BAG [--json FILE]``: the metrics JSON of ``quadnn sim --json``.
- ``quadnn bag info BAG`` / ``quadnn bag recover BAG OUT``: topics, counts, metadata and
  damage; rewrite the intact part of a damaged bag as a complete one.
- ``quadnn bag params BAG [OUT.yaml]``: the controller's recorded parameters as a
  ``--params-file`` (fly the same configuration again).

A bad bag (missing, not MCAP, truncated, corrupt, without the topic needed, undecodable type)
prints one ``quadnn: error: FILE: [topic T: ]problem`` line and exits 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from msg_bridge.interfaces import CLOCK, WRENCH


def cmd_replay(args: argparse.Namespace) -> int:
    from quadnn_tools.replay import check_bag, parse_overrides

    if args.check:
        report = check_bag(args.bag, overrides=parse_overrides(args.set),
                           params_file=args.params, atol=args.atol, rtol=args.rtol)
        print(report.text())
        return 0 if report.ok else 1
    if args.set or args.params:
        print("quadnn: error: --set and --params only apply with --check", file=sys.stderr)
        return 2
    if args.player is None:
        print("quadnn: error: playing a bag over DDS needs the ROS 2 layer: run the `quadnn` "
              "or `replay` console script (quadnn_ros), or add --check", file=sys.stderr)
        return 2
    stats = args.player(args.bag, rate=args.rate, topics=args.topics or None, clock=args.clock,
                     wait_for_subscribers=args.wait)
    total = sum(stats.published.values())
    print(f"{args.bag}: published {total} messages in {stats.wall_s:.2f} s wall "
          f"(rate x{args.rate:g}): " + ", ".join(f"{t} {n}" for t, n in
                                                  sorted(stats.published.items())))
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from msg_bridge.bag import open_bag
    from quadnn_tools.flight_bag import plot_fig5, read_flight, run_description

    log, _counts = read_flight(args.bag)
    desc = run_description(open_bag(args.bag))
    metrics = desc.get("metrics") if isinstance(desc.get("metrics"), dict) else {}
    ss = args.ss_start if args.ss_start is not None else float(
        (metrics or {}).get("ss_start", 30.0))
    name = " / ".join(str(desc[k]) for k in ("scenario", "controller") if k in desc)
    plot_fig5(log, args.out, ss_start=ss, title=f"{name or Path(args.bag).name}: "
              f"{len(log.t)} commands, state from {log.meta.get('state_source')}")
    print(f"wrote {args.out}")
    return 0


def cmd_metrics(args: argparse.Namespace) -> int:
    from quadnn_tools.flight_bag import bag_metrics

    m = bag_metrics(args.bag, ss_start=args.ss_start)
    text = json.dumps(m, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)
    return 0


def cmd_bag(args: argparse.Namespace) -> int:
    from msg_bridge.bag import open_bag, recover
    from quadnn_tools.flight_bag import describe

    if args.action == "info":
        print(describe(open_bag(args.bag, tolerant=True)))
        return 0
    if args.action == "params":
        from quadnn_tools.replay import params_yaml

        text = params_yaml(open_bag(args.bag))
        if args.out is None:
            print(text, end="")
        else:
            args.out.write_text(text)
            print(f"wrote {args.out}")
        return 0
    if args.out is None:
        print("quadnn: error: bag recover needs OUT", file=sys.stderr)
        return 2
    rep = recover(args.bag, args.out)
    state = "was complete" if rep.damage is None else f"was damaged ({rep.damage})"
    print(f"{args.bag} {state}: wrote {rep.messages} messages on {len(rep.topics)} topics to "
          f"{args.out}")
    return 0


def add_bag_parsers(sub: Any) -> None:
    """Register ``replay``, ``plot``, ``metrics`` and ``bag`` on the ``quadnn`` subparsers."""
    r = sub.add_parser("replay", help="play a bag over DDS, or --check: recompute its commands")
    r.add_argument("bag", type=Path)
    r.add_argument("--check", action="store_true",
                   help=f"recompute every {WRENCH.name} from the recorded poses and parameters "
                        "and compare; exit 1 on a difference")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="--check: override a controller parameter (YAML value), repeatable")
    r.add_argument("--params", type=Path, default=None,
                   help="--check: take the controller's parameters from this params file "
                        "instead of the bag")
    r.add_argument("--atol", type=float, default=1e-9, help="--check: N or N m")
    r.add_argument("--rtol", type=float, default=1e-9, help="--check: relative")
    r.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    r.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    r.add_argument("--clock", action="store_true",
                   help=f"publish {CLOCK.name} from the bag's times (for use_sim_time nodes)")
    r.add_argument("--wait", type=float, default=2.0,
                   help="wall s to wait for subscribers before playing")
    r.set_defaults(func=cmd_replay, player=None)
    p = sub.add_parser("plot", help="the paper's Fig. 5 from a bag")
    p.add_argument("bag", type=Path)
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--ss-start", type=float, default=None, help="s, steady-state window start")
    p.set_defaults(func=cmd_plot)
    m = sub.add_parser("metrics", help="the metrics JSON (as quadnn sim --json) of a bag")
    m.add_argument("bag", type=Path)
    m.add_argument("--json", help="also write it here")
    m.add_argument("--ss-start", type=float, default=None)
    m.set_defaults(func=cmd_metrics)
    b = sub.add_parser("bag", help="inspect or recover a bag, or export its controller "
                                   "parameters")
    b.add_argument("action", choices=("info", "recover", "params"))
    b.add_argument("bag", type=Path)
    b.add_argument("out", type=Path, nargs="?", default=None,
                   help="recover: output bag (required); params: params file (default stdout)")
    b.set_defaults(func=cmd_bag)
