"""``opws scenarios``: list the built-in scenarios (and, with ``--profiles``, the profiles)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profiles", action="store_true", help="list the error profiles instead")


def run(args: argparse.Namespace) -> int:
    from firmware_model.world import load_profile, load_scenario, profile_names, scenario_names

    if args.profiles:
        for name in profile_names():
            print(f"{name:<16} {load_profile(name).description}")
        return 0
    for name in scenario_names():
        sc = load_scenario(name)
        length = f"{sc.path_length_m():.2f} m" if sc.path_length_m() else "-"
        print(f"{name:<16} {sc.duration_s:7.2f} s  {length:>8}  {sc.description}")
    return 0
