# shellcheck shell=bash
# tests/vm/cases/tdcimd_can.sh: vcan cases for tdcimd's CAN backend (`[backend] kind = "can"`),
# sourced by tests/vm/vcan-suite.sh (which provides $iface, $plant_sim, $work, $root,
# expect_frames, expect_none, n_lines). Each case starts its own candump, emulated drives
# (`tdcim-plant-sim serve --can`) and tdcimd at 25 Hz ($TDCIM_VM_CAN_RATE_HZ), and stops them. No timing assertions:
# the VM's clock is emulated; the checks are frames, bytes, states and counters.

can_rate_hz=${TDCIM_VM_CAN_RATE_HZ:-25}
can_period_us=$((1000000 / can_rate_hz))
can_miss_limit=3
# The controller the daemon runs, and the actuation delay it pairs, for the real-time cases.
# At 25 Hz the daemon's closed-loop check (docs/safety.md) refuses TDCIM whatever the delay,
# and TDC paired with one period (on a pure inertia in the range the loop does not settle);
# TDC unpaired settles. The circle runs the shipped TDCIM at 1 kHz in lockstep instead
# (can_use_lockstep below).
can_controller=tdc
can_delay=0
# 1: `tdcimd --lockstep`, the SYNC is the drives' simulated clock (docs/can.md "Lockstep").
can_lockstep=0
tdcimd_bin=$(dirname "$plant_sim")/tdcimd
can_dir=$work/can

# The daemon's CAN config for the VM: paper-scara-can.toml at 25 Hz with generous timeouts.
# Under TCG the drives answer SYNC after 0.6 ms (median) but up to 16 ms on a quiet host and
# several periods on a loaded one (tests/vm/README.md): the receive window is 75 % of the
# period, 3 missed cycles in a row make a fault, a sensor frame may be 3 periods old.
can_config() {
    mkdir -p "$can_dir"
    sed -e "s/^rate_hz = .*/rate_hz = $can_rate_hz/" \
        -e "s/^sensor_deadline_us = .*/sensor_deadline_us = $((can_period_us * 3 / 4))/" \
        -e "s/^miss_limit = .*/miss_limit = $can_miss_limit/" \
        -e "s/^interface = .*/interface = \"$iface\"/" \
        -e 's/^heartbeat_timeout_ms = .*/heartbeat_timeout_ms = 3000/' \
        -e 's/^sdo_timeout_ms = .*/sdo_timeout_ms = 2000/' \
        -e 's/^enable_timeout_ms = .*/enable_timeout_ms = 10000/' \
        -e 's/^lock_memory = .*/lock_memory = false/' \
        -e 's/^cpu_dma_latency = .*/cpu_dma_latency = false/' \
        -e "s/^kind = \"tdcim\"/kind = \"$can_controller\"/" \
        -e "s/^actuation_delay_cycles = 1/actuation_delay_cycles = $can_delay/" \
        "$root/daemon/config/paper-scara-can.toml" >"$can_dir/tdcimd.toml"
    if [[ $can_controller == tdc ]]; then
        # Table II's TDC Mbar.
        sed -i -e 's/^mbar = 0.03$/mbar = 0.1/' -e 's/^mbar = 0.0058$/mbar = 0.025/' "$can_dir/tdcimd.toml"
    fi
    if ((can_lockstep)); then
        # Lockstep: a SYNC waits this long for its TPDOs (TCG stalls the drives for up to a
        # few hundred ms on a loaded host) before it counts a miss.
        sed -i -e 's/^sensor_timeout_cycles = .*/&\nlockstep_timeout_ms = 2000/' "$can_dir/tdcimd.toml"
    fi
    printf '\n[safety]\nsensor_max_age_us = %d\n' $((can_period_us * can_miss_limit)) >>"$can_dir/tdcimd.toml"
    # The VM's root is the host's, read-only: the flight recorder writes next to the logs.
    printf '\n[recorder]\ndir = "%s"\n' "$can_dir/recordings" >>"$can_dir/tdcimd.toml"
    # The scenario at the daemon's period: the drives integrate one scenario period per SYNC.
    local period_s
    period_s=$(awk -v r="$can_rate_hz" 'BEGIN { printf "%.6f", 1 / r }')
    # Plant sub-steps of at most 400 us (100 at 25 Hz), at least the scenario's 20: the VM's
    # emulated CPU must integrate a period well within one.
    local substeps=$(( can_period_us / 400 > 20 ? can_period_us / 400 : 20 ))
    sed -e "s/^period_s = 0.001 .*/period_s = $period_s/" -e "s/^substeps = .*/substeps = $substeps/" \
        -e "/^# Synchronous RPDOs/{n;s/^actuation_delay_cycles = 1$/actuation_delay_cycles = $can_delay/}" \
        "$root/scenarios/paper-scara-can.toml" >"$can_dir/circle-vm.toml"
}

# can_start [TDCIMD ARGS...]: candump, drives and tdcimd; waits for READY (10 good cycles) and
# then for 10 more cycles without a fault. Emulation on a loaded host can stall the drives for
# several periods during bring-up, which is a real fault but not the one a case is about: such
# a setup is torn down and started again (3 attempts, each one reported).
can_start() {
    local attempt
    for attempt in 1 2 3; do
        if can_start_once "$@" && can_quiet_after_ready; then
            return 0
        fi
        echo "    setup attempt $attempt failed (before the case's action):"
        grep -E "CAN fault|-> Fault|ERROR|not READY" "$daemon_log" | head -3 | sed "s/^/      /"
        can_stop
        mv "$can_dir" "$can_dir.setup-$SECONDS-$attempt"
    done
    return 1
}

# can_quiet_after_ready: no fault in tdcimd's log 10 periods after READY.
can_quiet_after_ready() {
    sleep "$(awk -v r="$can_rate_hz" 'BEGIN { printf "%.3f", 10 / r }')"
    ! grep -qE "CAN fault|-> Fault" "$daemon_log"
}

can_start_once() {
    can_config
    can_log=$can_dir/candump.log
    log=$can_log # for the suite's expect_frames / n_lines
    daemon_log=$can_dir/tdcimd.log
    # A 32 MiB receive buffer: in lockstep on an idle host the bus runs faster than candump
    # writes its log, and with the default buffer the kernel dropped frames (87.6 % of the
    # circle's records matched; the telemetry itself was exact).
    stdbuf -oL candump -L -r 33554432 "$iface" >"$can_log" &
    can_dump_pid=$!
    sleep 0.3
    # Not under chrt: with the drives at SCHED_FIFO (70 or 90) the VM hung after the first
    # cases (two runs); at SCHED_OTHER their TPDOs are often 10-40 ms late under TCG.
    "$plant_sim" serve "$can_dir/circle-vm.toml" --can "$iface" --nodes 1,2 \
        --watchdog-ms 2000 >"$can_dir/plant.log" 2>&1 &
    can_plant_pid=$!
    sleep 0.5
    "$tdcimd_bin" --config "$can_dir/tdcimd.toml" --instance "vmcan$$" "$@" >"$daemon_log" 2>&1 &
    can_daemon_pid=$!
    local deadline=$((SECONDS + 60))
    until grep -q "ready:" "$daemon_log"; do
        if ! kill -0 "$can_daemon_pid" 2>/dev/null || ((SECONDS >= deadline)); then
            echo "    tdcimd not READY:"
            sed 's/^/      /' "$daemon_log" | tail -20
            return 1
        fi
        sleep 0.1
    done
}

# can_stop: SIGTERM to tdcimd (controlled stop, disable), then the drives and candump.
can_stop() {
    if [[ -n ${can_daemon_pid:-} ]]; then
        kill -TERM "$can_daemon_pid" 2>/dev/null
        local deadline=$((SECONDS + 20))
        while kill -0 "$can_daemon_pid" 2>/dev/null && ((SECONDS < deadline)); do sleep 0.1; done
        kill -KILL "$can_daemon_pid" 2>/dev/null
        wait "$can_daemon_pid" 2>/dev/null
    fi
    sleep 0.2
    [[ -n ${can_plant_pid:-} ]] && kill "$can_plant_pid" 2>/dev/null
    [[ -n ${can_dump_pid:-} ]] && kill "$can_dump_pid" 2>/dev/null
    wait "$can_plant_pid" "$can_dump_pid" 2>/dev/null
    can_daemon_pid= can_plant_pid= can_dump_pid=
}

can_frames() { awk '{print $3}' "$can_log"; }

# can_has REGEX [START]: a frame after line START (default 0) matches REGEX (grep -E). Not
# `grep -q` in a pipe: it exits at the first match and, under pipefail, the writer's SIGPIPE
# turns a found frame into a failure.
can_has() {
    can_frames | tail -n +"$((${2:-0} + 1))" | grep -E -- "$1" >/dev/null
}

# can_check_recording: the flight recorder file the fault named exists (written by the
# daemon's non-RT thread within 10 s) and holds cycles before and after the fault.
can_check_recording() {
    local path deadline=$((SECONDS + 10)) rows
    path=$(grep -o "flight recorder: [^ ]*\.csv" "$daemon_log" | head -n1 | cut -d' ' -f3)
    [[ -n $path ]] || { echo "    no flight recorder path in the log"; return 1; }
    until [[ -s $path ]]; do
        if ((SECONDS >= deadline)); then
            echo "    flight recorder $path not written"
            return 1
        fi
        sleep 0.2
    done
    rows=$(($(wc -l <"$path") - 1))
    echo "    flight recorder: $rows cycles in $(basename "$path")"
    ((rows >= 20))
}

# can_wait_log PATTERN [SECONDS]: the daemon log matches PATTERN (grep -E) in time.
can_wait_log() {
    local deadline=$((SECONDS + ${2:-15}))
    until grep -qE -- "$1" "$daemon_log"; do
        if ((SECONDS >= deadline)); then
            echo "    tdcimd log lacks /$1/:"
            sed 's/^/      /' "$daemon_log" | tail -15
            return 1
        fi
        sleep 0.1
    done
}

# The SYNCs between the first frame matching $1 (after line $2) and the first frame matching $3
# after it.
can_syncs_between() {
    can_frames | tail -n +"$(($2 + 1))" | awk -v a="$1" -v b="$3" '
        !on && $0 ~ a { on = 1; next }
        on && $0 == "080#" { n++ }
        on && $0 ~ b { print n; found = 1; exit }
        END { if (!found) print -1 }'
}

case_extra_tdcimd_power_on() {
    can_start || { can_stop; return 1; }
    local ok=0
    # NMT pre-operational, device type read, mode 10 written, NMT start, per node.
    expect_frames 0 000#8001 000#8002 601#4000100000000000 602#4000100000000000 \
        601#2F6060000A000000 000#0101 000#0102 || ok=1
    # Operation enabled in both drives' TPDO1 (statusword 0x0237, then position and torque).
    can_has '^181#3702[0-9A-F]{12}$' || { echo "    no OE TPDO1 from node 1"; ok=1; }
    can_has '^182#3702[0-9A-F]{12}$' || { echo "    no OE TPDO1 from node 2"; ok=1; }
    # The identity 0x1018 and the device name 0x1008 (segmented upload) are logged.
    grep -qF 'CAN node 2 (axis 1): vendor 0x7DC10000, product 0x00000402, revision 0x00010000, device name "tdcim emulated CiA 402 drive"' \
        "$daemon_log" || { echo "    no identity line for node 2 in the log"; ok=1; }
    local start
    start=$(n_lines_can)
    can_stop
    # Disable on exit: disable voltage (controlword 0) to both, then NMT pre-operational.
    can_has '^201#00000000$' "$start" || { echo "    no disable RPDO"; ok=1; }
    can_has '^000#8002$' "$start" || { echo "    no NMT pre-op on exit"; ok=1; }
    grep -E "CAN counters|ready" "$daemon_log" | sed 's/^/    /' | tail -2
    return $ok
}

n_lines_can() { wc -l <"$can_log"; }

# can_use_lockstep: the shipped TDCIM (paired with the RPDOs' one period) at the shipped
# 1 kHz, in lockstep: under TCG the drives do not answer a 1 ms SYNC in time (bring-up fails
# with "TPDO missing" even on an idle host), so the SYNC waits for their answers and they
# integrate one period per SYNC. Every frame still crosses vcan, in the order a real bus
# carries it.
can_use_lockstep() {
    can_rate_hz=1000
    can_period_us=1000
    can_controller=tdcim
    can_delay=1
    can_lockstep=1
}

# The circle: TDCIM at 1 kHz in lockstep, within 1.5x of the offline chain (the socketpair
# test shows the two bit-identical).
case_extra_tdcimd_circle() {
    (
        can_use_lockstep
        circle_case 1.5 --lockstep
    )
}

# The comparison: TDC at the suite's real-time 25 Hz, within 2.5x of offline (emulation
# delays TPDOs).
case_extra_tdcimd_circle_tdc_realtime() {
    circle_case 2.5
}

# circle_case BOUND [TDCIMD ARGS...]: the scenario's circle, checked frame by frame against
# the telemetry, and its max error at most BOUND times the offline chain's.
circle_case() {
    local bound=$1
    shift
    can_start --trajectory "$can_dir/circle-vm.toml" --controller "$can_controller" \
        --telemetry-csv "$can_dir/telemetry.csv" "$@" || { can_stop; return 1; }
    local ok=0
    can_wait_log "TrajectoryDone|trajectory done" 180 || ok=1
    can_stop
    grep -qE "CAN fault|-> Fault" "$daemon_log" && { echo "    fault:"; grep -E "CAN fault|-> Fault" "$daemon_log" | head -3; ok=1; }
    # Per cycle (between SYNCs) while running: TPDO1 (statusword 0x0237 + position) and TPDO2
    # (velocity) of both nodes, then both RPDOs (controlword 0x000F + torque); and every
    # running telemetry record matched, in order, to one cycle's bytes: positions and
    # velocities decode exactly to its q and qd, the RPDO torques are its tau in per mille.
    python3 "$here/check-candump.py" "$can_log" "$can_dir/telemetry.csv" --nodes 1,2 \
        --counts-per-rev 4096 --gear 10 --rated-mnm 3000 --min-cycles $((can_rate_hz * 3)) || ok=1
    # A sample cycle, as candump logged it.
    can_frames | awk '$0=="080#"{n++} n==150' | head -8 | tr '\n' ' ' | sed 's/^/    cycle 150: /'
    echo
    # Tracking error against the same scenario (its [drive] chain included), controller and
    # rate run offline in this VM (no bound on timing): the socketpair test shows the two
    # bit-identical when no TPDO is late; here emulation adds late TPDOs.
    local offline_deg measured_deg
    offline_deg=$("$plant_sim" offline "$can_dir/circle-vm.toml" --controller "$can_controller" --json |
        awk -F': ' '/"max_error_deg"/ { v = $2 + 0; if (v > m) m = v } END { printf "%.4f", m }')
    measured_deg=$(awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i ~ /^e_rad_/) c[++n] = i; next }
        { for (k = 1; k <= n; k++) { v = $(c[k]); if (v < 0) v = -v; if (v > m) m = v } }
        END { printf "%.4f", m * 180 / 3.141592653589793 }' "$can_dir/telemetry.csv")
    echo "    $can_controller: max |e| over CAN $measured_deg deg, offline at $can_rate_hz Hz $offline_deg deg"
    awk -v a="$measured_deg" -v b="$offline_deg" -v k="$bound" 'BEGIN { exit !(b > 0 && a <= k * b) }' || {
        echo "    more than ${bound}x the offline error"
        ok=1
    }
    return $ok
}

case_extra_tdcimd_drive_stops_answering() {
    can_start || { can_stop; return 1; }
    local ok=0 start n
    start=$(n_lines_can)
    # Mute node 2 (simulation object 0x2F01 := 1): it neither answers nor sends after the ack.
    cansend "$iface" 602#2F012F0001000000
    can_wait_log "CAN fault: node 2: TPDO missing" 60 || ok=1
    can_check_recording || ok=1
    sleep 0.5
    # Quick stop to node 1 (controlword 0x0002, torque 0) within 3 cycles of node 2's last TPDO.
    n=$(can_syncs_between '^582#60012F' "$start" '^201#02000000$')
    echo "    SYNCs from the mute to node 1's quick stop: $n"
    ((n >= 0 && n <= 4)) || ok=1
    # Node 1 reports Quick stop active (0x0217), then Switch on disabled (0x0250) per 0x605A.
    can_has '^181#(1702|5002)' "$start" || { echo "    node 1 not quick-stopped"; ok=1; }
    grep -E "CAN fault|-> Fault" "$daemon_log" | head -2 | sed 's/^/    /'
    can_stop
    return $ok
}

case_extra_tdcimd_emcy() {
    can_start || { can_stop; return 1; }
    local ok=0
    # An EMCY from "node 1" with error code 0x2310 (output overcurrent), register 0x03.
    cansend "$iface" 081#1023030000000000
    can_wait_log "CAN fault: node 1: EMCY error code 0x2310" 60 || ok=1
    can_wait_log "-> Fault" 60 || ok=1
    can_check_recording || ok=1
    sleep 0.3
    can_has '^202#02000000$' || { echo "    node 2 not quick-stopped"; ok=1; }
    grep -E "CAN fault|-> Fault" "$daemon_log" | head -2 | sed 's/^/    /'
    can_stop
    return $ok
}

case_extra_tdcimd_noise() {
    can_start || { can_stop; return 1; }
    local ok=0
    # 2000 frames on ids nobody uses while the loop runs (1 ms apart: the socket drains
    # them every cycle; a flood past its receive buffer would be dropped by the kernel).
    # cangen at nice 19: it stands for another node on the bus, not for a process competing
    # for the (emulated, slow) CPU with the drives and the daemon.
    nice -n 19 cangen "$iface" -I 123 -L 8 -D r -g 1 -n 1000 &&
        nice -n 19 cangen "$iface" -I 7E5 -L 8 -D r -g 1 -n 1000 || ok=1
    sleep 1
    kill -0 "$can_daemon_pid" || ok=1
    can_stop
    grep -qE "CAN fault|-> Fault" "$daemon_log" && { echo "    fault on noise"; ok=1; }
    local ignored
    ignored=$(grep "CAN counters" "$daemon_log" | tail -n1 | sed -n 's/.*(ignored \([0-9]*\),.*/\1/p')
    grep "CAN counters" "$daemon_log" | tail -n1 | sed 's/^.*CAN counters/    counters/'
    echo "    ignored frames: ${ignored:-?}"
    ((${ignored:-0} >= 2000)) || ok=1
    return $ok
}

case_extra_tdcimd_bus_off() {
    can_start || { can_stop; return 1; }
    local ok=0
    # An error frame with CAN_ERR_BUSOFF (cansend: an id with bit 29 set is an error frame).
    cansend "$iface" 20000040#0000000000000000
    can_wait_log "CAN fault: CAN bus-off" 60 || ok=1
    can_wait_log "-> Fault" 60 || ok=1
    can_check_recording || ok=1
    grep -E "CAN fault|-> Fault" "$daemon_log" | head -2 | sed 's/^/    /'
    can_stop
    return $ok
}
