#!/usr/bin/env python3
"""Checks a `candump -L` capture of tdcimd's CAN cycle against the daemon's telemetry CSV.

Used by tests/vm/cases/tdcimd_can.sh (circle case); runs in the VM or on any vcan host.

Per SYNC cycle while running (RPDO controlword 0x000F): both drives' TPDO1 (8 bytes:
statusword 0x0237 Operation enabled, position i32) and TPDO2 (4 bytes: velocity i32) come
after the SYNC and before that cycle's RPDOs (4 bytes: controlword 0x000F, torque i16).

Then the bytes are tied to what the daemon did: every running telemetry record is matched, in
order, to one cycle whose TPDO1 positions decode (counts * 2 pi / (counts_per_rev * gear)) to
exactly the record's q_rad, whose TPDO2 velocities decode to its qd_rad_s, and whose RPDO torques are the record's tau_nm in per mille of the
rated motor torque (tau / gear / rated, rounded half away from zero as the daemon does). Exits 1 with the reasons when a check fails.
"""

import argparse
import csv
import math
import sys

RUNNING_STATE = 2  # tdcim_shm_types::State::Running


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("candump", help="candump -L log")
    parser.add_argument("telemetry", help="tdcimd --telemetry-csv file")
    parser.add_argument("--nodes", default="1,2", help="node ids in joint order")
    parser.add_argument("--counts-per-rev", type=int, default=4096)
    parser.add_argument("--gear", type=float, default=10.0)
    parser.add_argument("--rated-mnm", type=int, default=3000)
    parser.add_argument(
        "--torque-tolerance", type=int, default=0, help="per mille the RPDO may differ by"
    )
    parser.add_argument("--min-cycles", type=int, default=150)
    parser.add_argument(
        "--min-matched",
        type=float,
        default=0.95,
        help="share of running telemetry records that must match a cycle's bytes",
    )
    return parser.parse_args()


def le_signed(hex_bytes):
    """Little-endian two's complement integer from a hex string."""
    raw = bytes.fromhex(hex_bytes)
    return int.from_bytes(raw, "little", signed=True)


def round_half_away(value):
    """Rounds as Rust's f64::round does (half away from zero), not to even."""
    return int(math.copysign(math.floor(abs(value) + 0.5), value))


def read_cycles(path):
    """SYNC-delimited cycles: lists of (cob_id, data hex) after each SYNC."""
    cycles = []
    current = None
    with open(path, encoding="ascii", errors="replace") as log:
        for line in log:
            fields = line.split()
            if len(fields) < 3 or "#" not in fields[2]:
                continue
            cob_hex, data = fields[2].split("#", 1)
            cob_id = int(cob_hex, 16)
            if cob_id == 0x080:
                current = []
                cycles.append(current)
            elif current is not None:
                current.append((cob_id, data.upper()))
    return cycles


def check_cycle(frames, nodes):
    """(running, problems, (positions, velocities), torques) of one cycle."""
    first = {}
    for position, (cob_id, data) in enumerate(frames):
        first.setdefault(cob_id, (position, data))
    rpdos = [first.get(0x200 + node) for node in nodes]
    running = all(r is not None and r[1].startswith("0F00") for r in rpdos)
    if not running:
        return False, [], None, None
    problems = []
    positions = []
    velocities = []
    torques = []
    for node, rpdo in zip(nodes, rpdos):
        tpdo1 = first.get(0x180 + node)
        tpdo2 = first.get(0x280 + node)
        if tpdo1 is None or tpdo2 is None:
            problems.append(f"node {node}: TPDO{'1' if tpdo1 is None else '2'} missing")
            continue
        if len(tpdo1[1]) != 16 or not tpdo1[1].startswith("3702"):
            problems.append(f"node {node}: TPDO1 {tpdo1[1]} is not 0x0237 + i32")
        if len(tpdo2[1]) != 8:
            problems.append(f"node {node}: TPDO2 {tpdo2[1]} is not 4 bytes")
        if len(rpdo[1]) != 8:
            problems.append(f"node {node}: RPDO {rpdo[1]} is not 4 bytes")
        if rpdo[0] < max(tpdo1[0], tpdo2[0]):
            problems.append(f"node {node}: RPDO before its TPDOs")
        positions.append(le_signed(tpdo1[1][4:12]))
        velocities.append(le_signed(tpdo2[1][0:8]))
        torques.append(le_signed(rpdo[1][4:8]))
    if problems:
        return True, problems, None, None
    return True, [], (positions, velocities), torques


def read_records(path, n_joints):
    with open(path, newline="", encoding="ascii") as file:
        rows = list(csv.reader(file))
    header = rows[0]
    q_cols = [i for i, name in enumerate(header) if name.startswith("q_rad_")][:n_joints]
    qd_cols = [i for i, name in enumerate(header) if name.startswith("qd_rad_s_")][:n_joints]
    tau_cols = [i for i, name in enumerate(header) if name.startswith("tau_nm_")][:n_joints]
    state_col = header.index("state")
    records = []
    for row in rows[1:]:
        if int(row[state_col]) != RUNNING_STATE:
            continue
        records.append(
            (
                [float(row[i]) for i in q_cols],
                [float(row[i]) for i in qd_cols],
                [float(row[i]) for i in tau_cols],
            )
        )
    return records


def main():
    args = parse_args()
    nodes = [int(n) for n in args.nodes.split(",")]
    counts_per_rad = args.counts_per_rev * args.gear / (2 * math.pi)
    cycles = read_cycles(args.candump)
    n_running = 0
    n_good = 0
    bad_examples = []
    decoded = []
    for frames in cycles[:-1]:  # the last cycle may be cut off by the capture's end
        running, problems, positions, torques = check_cycle(frames, nodes)
        if not running:
            continue
        n_running += 1
        if problems:
            if len(bad_examples) < 3:
                bad_examples.append("; ".join(problems))
            continue
        n_good += 1
        decoded.append((positions, torques))
    print(
        f"    candump: {len(cycles)} SYNCs, {n_running} running cycles, {n_good} with both "
        "drives' TPDO1 (0x0237) and TPDO2, then their RPDOs (0x000F), exact lengths"
    )
    for example in bad_examples:
        print(f"      e.g. {example}")

    records = read_records(args.telemetry, len(nodes))
    matched = 0
    cursor = 0
    worst_torque_step = 0
    for q_rad, qd_rad_s, tau_nm in records:
        want_counts = [round(q * counts_per_rad) for q in q_rad]
        want_counts_per_s = [round(qd * counts_per_rad) for qd in qd_rad_s]
        exact = [
            abs(c / counts_per_rad - x) <= 1e-12
            for c, x in zip(want_counts + want_counts_per_s, q_rad + qd_rad_s)
        ]
        if not all(exact):
            continue  # not an encoder reading: a stale or synthesised sample
        want_permille = [round_half_away(t / args.gear * 1e6 / args.rated_mnm) for t in tau_nm]
        for index in range(cursor, min(cursor + 50, len(decoded))):
            positions, torques = decoded[index]
            if positions != (want_counts, want_counts_per_s):
                continue
            steps = [abs(a - b) for a, b in zip(torques, want_permille)]
            if max(steps) <= args.torque_tolerance:
                worst_torque_step = max(worst_torque_step, max(steps))
                matched += 1
                cursor = index + 1
                break
    share = matched / len(records) if records else 0.0
    print(
        f"    telemetry: {len(records)} running records, {matched} ({share:.1%}) matched in order "
        f"to a cycle's TPDO1 positions and TPDO2 velocities (exact counts) and RPDO torques (within "
        f"{worst_torque_step} per mille)"
    )
    failures = []
    if n_running < args.min_cycles:
        failures.append(f"{n_running} running cycles < {args.min_cycles}")
    if n_good < 0.9 * n_running:
        failures.append(f"only {n_good} of {n_running} cycles well formed")
    if share < args.min_matched:
        failures.append(f"only {share:.1%} of records matched the bytes on the bus")
    for failure in failures:
        print(f"    FAIL: {failure}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
