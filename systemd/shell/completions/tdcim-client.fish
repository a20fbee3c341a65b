# Print an optspec for argparse to handle cmd's options that are independent of any subcommand.
function __fish_tdcim_client_global_optspecs
    string join \n instance= json timeout-ms= h/help V/version
end

function __fish_tdcim_client_needs_command
    # Figure out if the current invocation already has a command.
    set -l cmd (commandline -opc)
    set -e cmd[1]
    argparse -s (__fish_tdcim_client_global_optspecs) -- $cmd 2>/dev/null
    or return
    if set -q argv[1]
        # Also print the command, so this can be used to figure out what it is.
        echo $argv[1]
        return 1
    end
    return 0
end

function __fish_tdcim_client_using_subcommand
    set -l cmd (__fish_tdcim_client_needs_command)
    test -z "$cmd"
    and return 1
    contains -- $cmd[1] $argv
end

complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -s h -l help -d 'Print help (see more with \'--help\')'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -s V -l version -d 'Print version'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "gen" -d 'Generate a trajectory file (CSV, or JSON with a .json --out)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "check" -d 'Check a trajectory file locally (syntax, finite numbers, increasing time, limits)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "upload" -d 'Upload a trajectory file to the daemon (atomic: whole or nothing)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "start" -d 'Start the committed trajectory'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "stop" -d 'Controlled stop: jerk-limited deceleration to hold'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "hold" -d 'Pause the trajectory clock and hold'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "resume" -d 'Resume after hold'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "estop" -d 'Emergency stop: torque off now, fault state'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "reset" -d 'Reset a fault (back to ready, holding)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "status" -d 'Print the daemon\'s status'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "set-params" -d 'Change controller parameters (bumpless switch in the daemon)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "stream" -d 'Stream setpoints (t, q[, qd]) from a file or stdin (`-`) to the daemon'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "dump" -d 'Dump the daemon\'s flight recorder to a file'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "watch" -d 'Live terminal view of the telemetry (10 Hz)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "record" -d 'Record every telemetry cycle to MCAP (.mcap) or CSV'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "foxglove" -d 'Serve the live telemetry to Foxglove (WebSocket, foxglove.sdk.v1), with the channels `record --out x.mcap` writes'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "plot" -d 'Plot run CSVs: tracking error, torque, and the SCARA XY path'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "demo" -d 'Run the paper\'s SCARA circle with TDC and TDCIM over shared memory and compare'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "completions" -d 'Print shell completions to stdout (e.g. `tdcim-client completions bash > ~/.local/share/bash-completion/completions/tdcim-client`; the Debian package installs them)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "man" -d 'Print the man page (roff) to stdout (the Debian package installs it)'
complete -c tdcim-client -n "__fish_tdcim_client_needs_command" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l out -d 'Output file (CSV, or JSON if it ends in .json); stdout if absent' -r -F
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l rate -d 'Knots per second' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l joints -d 'Joint names, comma separated (default: shoulder,elbow for the circle, else j0,j1,...)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l center -d 'Circle centre x,y (m)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l radius -d 'Circle radius (m)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l period -d 'Circle lap time (s)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l links -d 'Link lengths l1,l2 (m)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l start-angle -d 'Circle start angle (rad)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l elbow -d 'Elbow branch: left (positive elbow angle) or right' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l amplitude -d 'Sine amplitude per joint (rad)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l frequency -d 'Sine frequency per joint (Hz)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l offset -d 'Sine centre per joint (rad)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l from -d 'p2p start per joint (rad)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l to -d 'p2p end per joint (rad)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l q -d 'Hold positions per joint (rad)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l duration -d 'Duration (s) of sine, p2p and hold' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand gen" -s h -l help -d 'Print help (see more with \'--help\')'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -l max-velocity -d 'Velocity limit per joint (rad/s; one value for all), on top of the daemon\'s' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -l max-acceleration -d 'Acceleration limit per joint (rad/s²), on top of the daemon\'s' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -l joints -d 'Joint names the file\'s columns are mapped by, in the daemon\'s order (default: the daemon\'s own; given to upload or stream they must equal the daemon\'s)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -l max-points -d 'With --joints (offline): the capacity to check against, points (default 8192, the daemon\'s default trajectory.max_points)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand check" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l id -d 'Trajectory id (default: chosen from the clock)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l max-velocity -d 'Velocity limit per joint (rad/s; one value for all), on top of the daemon\'s' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l max-acceleration -d 'Acceleration limit per joint (rad/s²), on top of the daemon\'s' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l joints -d 'Joint names the file\'s columns are mapped by, in the daemon\'s order (default: the daemon\'s own; given to upload or stream they must equal the daemon\'s)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l queue -d 'Queue it in the daemon (`UPLOAD_FLAG_QUEUE`): it starts when the running trajectory ends (its first point must be that one\'s last), or at once if nothing runs'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l splice -d 'Splice it onto the running trajectory (`UPLOAD_FLAG_SPLICE`): C2-continuous, at `trajectory.splice_lead_s` ahead of its clock (its first point must be near the running trajectory\'s position there), or at once if nothing runs'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l start -d 'Start the trajectory right after the commit'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand upload" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand start" -l id -d 'Trajectory id (0: the committed one)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand start" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand start" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand start" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand start" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stop" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stop" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stop" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stop" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand hold" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand hold" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand hold" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand hold" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand resume" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand resume" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand resume" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand resume" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand estop" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand estop" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand estop" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand estop" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand reset" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand reset" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand reset" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand reset" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand status" -l wait -d 'Wait up to this long for a daemon to answer and leave init (for scripts that start one: `tdcimd ... & tdcim-client status --wait 30s`)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand status" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand status" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand status" -l until-idle -d 'With --wait: wait until the daemon is ready with no motion left to run (holding, nothing running, stopping or queued); a fault on the way is an error (exit 1)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand status" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand status" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l mbar -d 'Constant inertia estimate per joint (kg m²)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l kd -d 'Derivative gain per joint (1/s)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l kp -d 'Proportional gain per joint (1/s²)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l torque-limit -d 'Torque limit per joint (Nm; inf for none)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l tde-cutoff -d 'Delay-estimate low-pass cut-off (Hz; 0 disables it)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l controller -d 'Controller: tdc, tdcim or pd' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand set-params" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stream" -l rate -d 'Send rate (Hz): the file is resampled through its spline at this rate (default: the file\'s own points at their times)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stream" -l joints -d 'Joint names of the columns, in the daemon\'s order (default: the daemon\'s own; if given they must equal the daemon\'s)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stream" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stream" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stream" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand stream" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand dump" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand dump" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand dump" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand dump" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand watch" -l joints -d 'Joint names for the display (default: the daemon\'s, from its status answer)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand watch" -l duration -d 'Stop after this long (default: until Ctrl-C)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand watch" -l count -d 'Stop after this many snapshots that show telemetry (one every 100 ms)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand watch" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand watch" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand watch" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand watch" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l out -d 'Output: .mcap (Foxglove, PlotJuggler) or .csv' -r -F
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l duration -d 'Daemon time to record (frame deadlines; in lockstep the simulated time), e.g. 10s, 500ms; default until Ctrl-C' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l cycles -d 'Number of cycles to record (e.g. 10000 for 10 s at 1 kHz)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l tail -d 'Cycles kept after the motion with --until-idle' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l joints -d 'Joint names for the columns (default: the daemon\'s, from its status answer)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l silence-timeout -d 'Give up when no frame arrives for this long' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l links -d 'Link lengths l1,l2 (m) of the MCAP\'s SCARA tool path (/tdcim/tool, two joints or more; the daemon does not report its kinematics): default the paper\'s SCARA, as in scenarios/paper-scara-circle.toml' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l start -d 'Send Start (the committed or loaded trajectory) once recording, so that the whole motion is in the file: `record --out run.mcap --start --until-idle`'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l until-idle -d 'Stop once a motion has run and the daemon is back to ready (plus --tail cycles)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand record" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -l port -d 'TCP port of the WebSocket server (0: any free port, said at start)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -l host -d 'Address to listen on (127.0.0.1: this machine only; 0.0.0.0 to let others connect)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -l joints -d 'Joint names (default: the daemon\'s)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -l links -d 'Link lengths l1,l2 (m) of the SCARA tool path (/tdcim/tool, two joints or more; the daemon does not report its kinematics): default the paper\'s SCARA, as in scenarios/paper-scara-circle.toml' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand foxglove" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l out -d 'Output PNG' -r -F
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l labels -d 'Legend labels, one per run (default: file stems)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l links -d 'Link lengths l1,l2 for the XY path (m)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l title -d 'Figure title' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l no-xy -d 'Skip the XY panels even for 2 joints'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand plot" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l scenario -d 'Plant scenario (default: scenarios/paper-scara-circle.toml, here or in the repository)' -r -F
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l config -d 'Daemon configuration (default: daemon/config/paper-scara.toml)' -r -F
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l out-dir -d 'Output directory for recordings and plots' -r -F
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l rate -d 'Knots per second of the uploaded circle' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l lockstep -d 'Lockstep instead of real time (deterministic, faster than real time)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand demo" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand completions" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand completions" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand completions" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand completions" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand man" -l instance -d 'Daemon instance (service prefix; empty for the default instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand man" -l timeout-ms -d 'How long to wait for the daemon\'s answer to one request, ms' -r
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand man" -l json -d 'Print machine-readable JSON instead of text'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand man" -s h -l help -d 'Print help'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "gen" -d 'Generate a trajectory file (CSV, or JSON with a .json --out)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "check" -d 'Check a trajectory file locally (syntax, finite numbers, increasing time, limits)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "upload" -d 'Upload a trajectory file to the daemon (atomic: whole or nothing)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "start" -d 'Start the committed trajectory'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "stop" -d 'Controlled stop: jerk-limited deceleration to hold'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "hold" -d 'Pause the trajectory clock and hold'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "resume" -d 'Resume after hold'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "estop" -d 'Emergency stop: torque off now, fault state'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "reset" -d 'Reset a fault (back to ready, holding)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "status" -d 'Print the daemon\'s status'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "set-params" -d 'Change controller parameters (bumpless switch in the daemon)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "stream" -d 'Stream setpoints (t, q[, qd]) from a file or stdin (`-`) to the daemon'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "dump" -d 'Dump the daemon\'s flight recorder to a file'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "watch" -d 'Live terminal view of the telemetry (10 Hz)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "record" -d 'Record every telemetry cycle to MCAP (.mcap) or CSV'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "foxglove" -d 'Serve the live telemetry to Foxglove (WebSocket, foxglove.sdk.v1), with the channels `record --out x.mcap` writes'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "plot" -d 'Plot run CSVs: tracking error, torque, and the SCARA XY path'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "demo" -d 'Run the paper\'s SCARA circle with TDC and TDCIM over shared memory and compare'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "completions" -d 'Print shell completions to stdout (e.g. `tdcim-client completions bash > ~/.local/share/bash-completion/completions/tdcim-client`; the Debian package installs them)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "man" -d 'Print the man page (roff) to stdout (the Debian package installs it)'
complete -c tdcim-client -n "__fish_tdcim_client_using_subcommand help; and not __fish_seen_subcommand_from gen check upload start stop hold resume estop reset status set-params stream dump watch record foxglove plot demo completions man help" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
