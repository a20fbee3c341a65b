#!/usr/bin/env bash
# tests/vm/vcan-suite.sh: the vcan suite. Runs inside the VM (tests/vm/run-vcan) or on any
# machine with vcan0 up. Drives the emulated CiA 402 drives of `tdcim-plant-sim serve --can`
# with cansend and checks candump's bytes; then runs the Rust vcan tests (TDCIM_VCAN=1).
# Each case is a function `case_<name>`; more cases (the tdcimd CAN master) go into
# tests/vm/cases/*.sh, which are sourced and whose case_* functions run too.
set -uo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
iface=${TDCIM_VCAN_IFACE:-vcan0}
bin_dir=${TDCIM_BIN_DIR:-}
if [[ -z $bin_dir ]]; then
    if [[ -x $root/target/release/tdcim-plant-sim ]]; then
        bin_dir=$root/target/release
    else
        bin_dir=$root/target/debug
    fi
fi
plant_sim=$bin_dir/tdcim-plant-sim
scenario=$root/scenarios/paper-scara-circle.toml
work=$(mktemp -d)
log=$work/candump.log
n_pass=0
n_fail=0
failed=()

if ! ip link show "$iface" >/dev/null 2>&1; then
    echo "SKIPPED: no vcan ($iface missing): run tests/vm/run-vcan, or set TDCIM_VCAN=1 with vcan0 up"
    exit 77
fi
[[ -x $plant_sim ]] || {
    echo "FAIL: $plant_sim not built (cargo build --release -p tdcim-plant-sim on the host)"
    exit 1
}

cleanup() {
    [[ -n ${plant_pid:-} ]] && kill "$plant_pid" 2>/dev/null
    [[ -n ${dump_pid:-} ]] && kill "$dump_pid" 2>/dev/null
    wait 2>/dev/null
    rm -rf "$work"
}
trap cleanup EXIT

# Frames logged so far (candump -L lines: "(time) vcan0 ID#DATA").
n_lines() { wc -l <"$log"; }
frames_since() { tail -n +"$(($1 + 1))" "$log" | awk '{print $3}'; }

# expect_frames START FRAME...: each FRAME appears, in this order, among the frames logged
# after line START (other frames may be interleaved), within 5 s.
expect_frames() {
    local start=$1 deadline=$((SECONDS + 5)) got
    shift
    (($# > 0)) || return 0
    local want="$*" patterns=() frame
    for frame in "$@"; do patterns+=(-e "$frame"); done
    while :; do
        got=$(frames_since "$start" | grep -xF "${patterns[@]}" | tr '\n' ' ')
        [[ ${got% } == "$want" || ${got% } == "$want "* ]] && return 0
        if ((SECONDS >= deadline)); then
            echo "    expected: $want"
            echo "    got:      $(frames_since "$start" | tr '\n' ' ')"
            return 1
        fi
        sleep 0.05
    done
}

# expect_none START REGEX: no frame matching REGEX after line START.
expect_none() {
    local hits
    hits=$(frames_since "$1" | grep -E "$2" || true)
    if [[ -n $hits ]]; then
        echo "    unexpected frames: $(echo "$hits" | tr '\n' ' ')"
        return 1
    fi
}

# send_expect FRAME EXPECTED...: cansend FRAME and expect it and the EXPECTED frames (in
# this order) after it. vcan on SMP does not order frames of different senders, so the
# request may be logged after the answer.
send_expect() {
    local start frame=$1
    shift
    start=$(n_lines)
    cansend "$iface" "$frame" && expect_frames "$start" "$frame" && expect_frames "$start" "$@"
}

run_case() {
    local name=$1 t0=$SECONDS
    if [[ -n ${TDCIM_VM_CASES:-} && ! $name =~ $TDCIM_VM_CASES ]]; then
        return 0
    fi
    echo "--- case $name"
    if "case_$name"; then
        n_pass=$((n_pass + 1))
        echo "PASS $name ($((SECONDS - t0)) s)"
    else
        n_fail=$((n_fail + 1))
        failed+=("$name")
        echo "FAIL $name"
        save_artifacts "$name"
    fi
}

# save_artifacts CASE: copies the case's logs (candump, daemon, plant, telemetry) to
# $TDCIM_VM_ARTIFACTS/CASE (run-vcan sets it to its results share; --keep keeps it).
save_artifacts() {
    [[ -n ${TDCIM_VM_ARTIFACTS:-} && -d $TDCIM_VM_ARTIFACTS ]] || return 0
    local dest=$TDCIM_VM_ARTIFACTS/$1
    mkdir -p "$dest" && cp -r "$work"/. "$dest"/ 2>/dev/null
    echo "    logs: $dest"
}

start_plant() {
    # Line-buffered: a check must see every frame candump has received.
    stdbuf -oL candump -L "$iface" >"$log" &
    dump_pid=$!
    sleep 0.3
    "$plant_sim" serve "$scenario" --can "$iface" --nodes 1,2 --watchdog-ms 2000 \
        >"$work/plant.log" 2>&1 &
    plant_pid=$!
}

case_boot_up() {
    start_plant
    expect_frames 0 701#00 702#00
}

case_sdo_server() {
    # statusword 0x6041: Switch on disabled | voltage enabled | remote = 0x0250
    send_expect 601#4041600000000000 581#4B41600050020000 &&
        # device type 0x1000 of node 2: 0x00020192 (CiA 402, servo)
        send_expect 602#4000100000000000 582#4300100092010200 &&
        # unknown object 0x2345: abort 0x06020000
        send_expect 601#4045230000000000 581#8045230000000206 &&
        # 0x6060 is one byte: a 2-byte write aborts with 0x06070010
        send_expect 601#2B6060000A000000 581#8060600010000706 &&
        # mode of operation := 10 (cyclic synchronous torque)
        send_expect 601#2F6060000A000000 581#6060600000000000 &&
        send_expect 601#4061600000000000 581#4F6160000A000000
}

case_nmt_and_sync() {
    local start
    # TPDO1 of node 1 synchronous (transmission type 1), then start node 1 only.
    send_expect 601#2F00180201000000 581#6000180200000000 || return 1
    start=$(n_lines)
    cansend "$iface" 000#0101
    expect_frames "$start" 000#0101 || return 1
    # Node 1 answers SYNC with TPDO1 = statusword 0x0250; node 2 (pre-operational) is silent.
    send_expect 080# 181#5002 || return 1
    sleep 0.3
    expect_none "$start" '^(182|282|382|482)#'
}

case_enable_and_watchdog() {
    local start sync_pid rpdo_pid enabled
    # RPDO1 (controlword, event driven): shutdown, switch on.
    send_expect 201#0600 || return 1
    send_expect 201#0700 || return 1
    # The watchdog is armed since NMT start and the VM is slow between commands, so SYNC and
    # the enable-operation RPDO come from cangen every 20 ms while the drive is enabled.
    start=$(n_lines)
    cangen "$iface" -I 080 -L 0 -g 20 &
    sync_pid=$!
    cangen "$iface" -I 201 -L 2 -D 0F00 -g 20 &
    rpdo_pid=$!
    # Operation enabled = 0x0237 in the TPDO answering SYNC.
    expect_frames "$start" 181#3702
    enabled=$?
    # The master "stops commanding": RPDOs stop, SYNC goes on. After the 2 s watchdog the
    # drive quick-stops with EMCY 0x8250 (RPDO timeout, register 0x11) and TPDOs report
    # Quick stop active (0x0217).
    kill "$rpdo_pid"
    start=$(n_lines)
    if ((enabled == 0)); then
        expect_frames "$start" 081#5082110000000000 181#1702
        enabled=$?
    fi
    kill "$sync_pid"
    wait "$sync_pid" "$rpdo_pid" 2>/dev/null
    ((enabled == 0)) || return 1
    send_expect 601#4041600000000000 581#4B41600017020000 || return 1
    # The plant sees no torque: the drive's target torque 0x6071 reads 0.
    send_expect 601#4071600000000000 581#4B71600000000000
}

case_emcy_on_injected_fault() {
    # Simulation object 0x2F00 := 0x2310 on node 2: ack, then EMCY 0x2310 register 0x03.
    send_expect 602#2B002F0010230000 582#60002F0000000000 082#1023030000000000 || return 1
    # Node 2 is in Fault (0x0218).
    send_expect 602#4041600000000000 582#4B41600018020000
}

case_noise_ignored() {
    local start
    start=$(n_lines)
    # 2000 frames on ids no drive uses (0x123, LSS 0x7E5), random data, no gap.
    cangen "$iface" -I 123 -L 8 -D r -g 0 -n 1000 &&
        cangen "$iface" -I 7E5 -L 8 -D r -g 0 -n 1000 || return 1
    sleep 0.5
    expect_none "$start" '^(08[12]|18[12]|58[12]|70[12])#' || return 1
    # The drives still answer.
    send_expect 601#4041600000000000 581#4B41600017020000 &&
        send_expect 602#4041600000000000 582#4B41600018020000 || return 1
    # The plant process is still alive.
    kill -0 "$plant_pid"
}

case_rust_vcan_tests() {
    local test_bin
    # Built on the host by `cargo test [--release] -p tdcim-plant-sim --no-run` (the newest of
    # the release and debug builds).
    test_bin=$(find "$root/target/release/deps" "$root/target/debug/deps" -maxdepth 1 -type f \
        -executable -name 'can_vcan-*' -printf '%T@ %p\n' 2>/dev/null | sort -n | tail -n1 |
        cut -d' ' -f2)
    if [[ -z $test_bin ]]; then
        echo "    can_vcan test binary not built: cargo test -p tdcim-plant-sim --no-run"
        return 1
    fi
    TDCIM_VCAN=1 TDCIM_VCAN_IFACE=vcan1 "$test_bin" --test-threads=1
}

cases=(boot_up sdo_server nmt_and_sync enable_and_watchdog emcy_on_injected_fault noise_ignored)
# TDCIM_VM_DAEMON_CASES=0 leaves out the tdcimd cases of cases/*.sh (to debug the drives
# alone), loudly. TDCIM_VM_CASES=REGEX runs only the cases whose names match.
if [[ ${TDCIM_VM_DAEMON_CASES:-1} == 0 ]]; then
    echo "NOT RUN: the tdcimd CAN cases (tests/vm/cases/*.sh), left out by TDCIM_VM_DAEMON_CASES=0."
else
    for extra in "$here"/cases/*.sh; do
        [[ -f $extra ]] || continue
        # shellcheck source=/dev/null
        source "$extra"
    done
fi
for name in "${cases[@]}"; do
    run_case "$name"
done
[[ -n ${plant_pid:-} ]] && kill "$plant_pid" 2>/dev/null
plant_pid=
for fn in $(declare -F | awk '{print $3}' | grep '^case_extra_'); do
    run_case "${fn#case_}"
done
run_case rust_vcan_tests

echo "vcan suite: $n_pass passed, $n_fail failed${failed:+ (${failed[*]})}"
if ((n_fail > 0)); then
    echo "--- plant log"
    cat "$work/plant.log" 2>/dev/null
    exit 1
fi
