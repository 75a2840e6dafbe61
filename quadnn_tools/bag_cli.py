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
- ``quadnn bag info BAG`` / ``quadnn bag recover BAG OUT``: topics, counts, metadata, damage
  and what the poses tell; rewrite the intact part of a damaged bag as a complete one.
- ``quadnn bag params BAG [OUT.yaml]``: the controller's recorded parameters as a
  ``--params-file`` (fly the same configuration again).

``BAG`` is an MCAP file, a rosbag2 folder (``metadata.yaml``) or a sqlite3 ``.db3`` file
(:func:`msg_bridge.bag.open_bag`). ``--namespace``, ``--pose-topic`` and ``--wrench-topic``
say where the flight is (:class:`quadnn_tools.topics.FlightTopics`). A bad bag (missing,
not a bag, truncated, corrupt, without the topic needed, undecodable type) prints one
``quadnn: error: FILE: [topic T: ]problem`` line and exits 2; notes (what a null metric needs)
go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from msg_bridge.interfaces import CLOCK, POSE, WRENCH


def topics_of(args: argparse.Namespace) -> Any:
    """The options' topics; None without any (the bag's own: root or its one namespace)."""
    from quadnn_tools.topics import FlightTopics

    if not (args.namespace or args.pose_topic or args.wrench_topic):
        return None
    return FlightTopics.resolve(args.namespace, pose=args.pose_topic, wrench=args.wrench_topic)


def _notes(notes: list[str]) -> None:
    for n in notes:
        print(n, file=sys.stderr)


def cmd_replay(args: argparse.Namespace) -> int:
    from quadnn_tools.replay import check_bag, parse_overrides

    if args.check:
        named = {k: v for k, v in (("pose", args.pose_topic), ("wrench", args.wrench_topic))
                 if v is not None}
        topics_of(args)  # the names are checked
        report = check_bag(args.bag, overrides=parse_overrides(args.set),
                           params_file=args.params, atol=args.atol, rtol=args.rtol,
                           namespace=args.namespace, topics_override=named)
        print(report.text())
        return 0 if report.ok else 1
    only_check = [f for f, v in (("--set", args.set), ("--params", args.params),
                                 ("--namespace", args.namespace),
                                 ("--pose-topic", args.pose_topic),
                                 ("--wrench-topic", args.wrench_topic)) if v]
    if only_check:
        print(f"quadnn: error: {', '.join(only_check)} only apply with --check (playback "
              "publishes the bag's topics as recorded; --topics picks them)", file=sys.stderr)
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
    from quadnn_tools.flight_bag import (
        commands_note,
        plot_fig5,
        plot_poses,
        read_flight,
        require_poses,
        run_description,
        window_note,
    )
    from quadnn_tools.topics import FlightTopics

    bag = open_bag(args.bag)
    tp = topics_of(args) or FlightTopics.found(bag)
    counts = bag.counts()
    if not counts.get(tp.wrench):
        require_poses(bag, tp)
        plot_poses(bag, tp.pose, args.out, title=f"{Path(args.bag).name}: poses on {tp.pose} "
                   f"(no commands on {tp.wrench}: Fig. 5 needs them)")
        _notes([commands_note(bag, tp)])
        print(f"wrote {args.out}")
        return 0
    log, _counts = read_flight(bag, tp)
    desc = run_description(bag)
    metrics = desc.get("metrics") if isinstance(desc.get("metrics"), dict) else {}
    ss = args.ss_start if args.ss_start is not None else float(
        (metrics or {}).get("ss_start", 30.0))
    name = " / ".join(str(desc[k]) for k in ("scenario", "controller") if k in desc)
    plot_fig5(log, args.out, ss_start=ss, title=f"{name or Path(args.bag).name}: "
              f"{len(log.t)} commands, state from {log.meta.get('state_source')}")
    source = "--ss-start" if args.ss_start is not None else (
        "the bag's run description" if "ss_start" in (metrics or {}) else "the default")
    note = window_note(ss, float(log.t[-1]) if len(log.t) else 0.0, source,
                       what="the figure shows no steady-state mean")
    _notes([note] if note else [])
    print(f"wrote {args.out}")
    return 0


def cmd_metrics(args: argparse.Namespace) -> int:
    from quadnn_tools.flight_bag import bag_metrics

    m = bag_metrics(args.bag, ss_start=args.ss_start, topics=topics_of(args))
    text = json.dumps(m, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)
    _notes(m.get("notes", []))
    return 0


def cmd_bag(args: argparse.Namespace) -> int:
    from msg_bridge.bag import open_bag, recover
    from quadnn_tools.flight_bag import describe

    if args.action == "info":
        print(describe(open_bag(args.bag, tolerant=True), topics_of(args)))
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
    rep = recover(args.bag, args.out)
    state = "was complete" if rep.damage is None else f"was damaged ({rep.damage})"
    print(f"{args.bag} {state}: wrote {rep.messages} messages on {len(rep.topics)} topics to "
          f"{args.out}")
    return 0


BAG_HELP = "the bag: an MCAP file, a rosbag2 folder (with metadata.yaml) or a sqlite3 .db3 file"
SS_HELP = ("start of the steady-state window (s; default: the run description's in the bag, "
           "else 30): the ss_* metrics average t >= this")


def add_topic_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--namespace", default="", metavar="NS",
                   help="read every default topic under this namespace (e.g. uav1: "
                        f"/uav1{POSE.name})")
    p.add_argument("--pose-topic", default=None, metavar="TOPIC",
                   help=f"the mocap poses (geometry_msgs/PoseStamped; default {POSE.name}; a "
                        "relative name is taken under --namespace)")
    p.add_argument("--wrench-topic", default=None, metavar="TOPIC",
                   help=f"the commands (geometry_msgs/WrenchStamped; default {WRENCH.name})")


def add_bag_parsers(sub: Any) -> None:
    """Register ``replay``, ``plot``, ``metrics`` and ``bag`` on the ``quadnn`` subparsers."""
    r = sub.add_parser("replay", help="play a bag over DDS, or --check: recompute its commands",
                       description="Play a bag over DDS with its timing, or with --check "
                                   "recompute every command from the recorded poses and "
                                   "parameters and compare.")
    r.add_argument("bag", type=Path, help=BAG_HELP)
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
    add_topic_options(r)
    r.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    r.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    r.add_argument("--clock", action="store_true",
                   help=f"publish {CLOCK.name} from the bag's times (for use_sim_time nodes)")
    r.add_argument("--wait", type=float, default=2.0,
                   help="wall s to wait for subscribers before playing")
    r.set_defaults(func=cmd_replay, player=None)
    p = sub.add_parser("plot", help="the paper's Fig. 5 from a bag (the poses alone without "
                                    "commands)")
    p.add_argument("bag", type=Path, help=BAG_HELP)
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--ss-start", type=float, default=None, metavar="S", help=SS_HELP)
    add_topic_options(p)
    p.set_defaults(func=cmd_plot)
    m = sub.add_parser("metrics", help="the metrics JSON (as quadnn sim --json) of a bag")
    m.add_argument("bag", type=Path, help=BAG_HELP)
    m.add_argument("--json", help="also write it here")
    m.add_argument("--ss-start", type=float, default=None, metavar="S", help=SS_HELP)
    add_topic_options(m)
    m.set_defaults(func=cmd_metrics)
    b = sub.add_parser("bag", help="inspect or recover a bag, or export its controller "
                                   "parameters")
    acts = b.add_subparsers(dest="action", required=True, metavar="{info,recover,params}")
    i = acts.add_parser("info", help="storage, topics with types and counts, metadata, damage "
                                     "and what the poses tell (rate, gaps, noise, rejections)")
    i.add_argument("bag", type=Path, help=BAG_HELP)
    add_topic_options(i)
    rc = acts.add_parser("recover", help="rewrite the intact part of a damaged MCAP bag (a "
                                         "recorder killed mid-flight) as a complete one")
    rc.add_argument("bag", type=Path, help="the damaged MCAP file")
    rc.add_argument("out", type=Path, help="the complete MCAP file to write")
    pr = acts.add_parser("params", help="the controller's recorded parameters as a "
                                        "--params-file")
    pr.add_argument("bag", type=Path, help=BAG_HELP)
    pr.add_argument("out", type=Path, nargs="?", default=None,
                    help="params file to write (default: stdout)")
    b.set_defaults(func=cmd_bag)
