# Print an optspec for argparse to handle cmd's options that are independent of any subcommand.
function __fish_tdcim_plant_sim_global_optspecs
    string join \n h/help V/version
end

function __fish_tdcim_plant_sim_needs_command
    # Figure out if the current invocation already has a command.
    set -l cmd (commandline -opc)
    set -e cmd[1]
    argparse -s (__fish_tdcim_plant_sim_global_optspecs) -- $cmd 2>/dev/null
    or return
    if set -q argv[1]
        # Also print the command, so this can be used to figure out what it is.
        echo $argv[1]
        return 1
    end
    return 0
end

function __fish_tdcim_plant_sim_using_subcommand
    set -l cmd (__fish_tdcim_plant_sim_needs_command)
    test -z "$cmd"
    and return 1
    contains -- $cmd[1] $argv
end

complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -s V -l version -d 'Print version'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "completions" -d 'Print shell completions to stdout (e.g. `tdcim-plant-sim completions bash > ~/.local/share/bash-completion/completions/tdcim-plant-sim`; the Debian package installs them)'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "man" -d 'Print the man page (roff) to stdout (the Debian package installs it)'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "offline" -d 'Run one controller on a scenario, in one process, as fast as the CPU allows'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "compare" -d 'Run TDC and TDCIM with the scenario\'s gains and print the Table III analogue'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "tune" -d 'Search per-joint Mbar minimising the maximum tracking error inside the stable region'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "inertia" -d 'Print each joint\'s inertia range `[min, max]` of M_jj over the workspace (a tdcimd joint\'s `inertia_kg_m2`) and the scenario\'s Mbar against it'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "serve" -d 'Serve the scenario\'s plant over iceoryx2 shared memory to tdcimd (exit: SIGTERM/SIGINT)'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_needs_command" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand completions" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand man" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand offline" -l controller -d 'Controller to run' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand offline" -l mbar -d 'Per-joint Mbar, comma separated (default: the scenario\'s for this controller)' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand offline" -l out -d 'Write one CSV row per control cycle here' -r -F
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand offline" -l json -d 'Print the summary as JSON'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand offline" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand compare" -l json -d 'Print JSON: {"scenario", "joints": [{"name", "tdc_max_deg", "tdcim_max_deg", "ratio"}]}'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand compare" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand tune" -l controller -d 'Controller to tune' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand tune" -l json -d 'Print the report as JSON'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand tune" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand inertia" -l limits -d 'Evaluate over this box on every joint, rad (`min,max`, e.g. the configuration\'s `position_limit_rad`) instead of the trajectory\'s workspace' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand inertia" -l json -d 'Print the report as JSON'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand inertia" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l instance -d 'Service prefix, so that private instances run side by side (same as tdcimd\'s; also from $TDCIM_INSTANCE)' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l watchdog-ms -d 'Drive watchdog: torque off after this long without a command, ms' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l sample-lead-us -d 'Real time (iceoryx2): sample this long before the daemon\'s next cycle is due, us' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l rtt-json -d 'Lockstep: write sensor -> command round-trip statistics (ns: p50, p99, p999, max, mean, n) to this JSON file at exit' -r -F
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l inject -d 'Test only: inject a fault (nan-at-cycle=N, freeze-encoder-at=N[+D], disturbance-nm=J:T@N[+D], pause-at=N); repeatable' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l can -d 'Emulate CiA 402 drives on this SocketCAN interface (e.g. vcan0) instead of iceoryx2' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l nodes -d 'CANopen node ids of the emulated drives, one per joint (with --can)' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l priority -d 'SCHED_FIFO priority of the plant, 1..=99 [default: 79, one below tdcimd\'s default `rt.priority` 80, in real time over iceoryx2; lockstep and --can run at normal priority unless this is given]' -r
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l lockstep -d 'Lockstep: each command advances the simulated clock by exactly one period'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -l no-rt -d 'Normal scheduling, whatever the mode'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand serve" -s h -l help -d 'Print help'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "completions" -d 'Print shell completions to stdout (e.g. `tdcim-plant-sim completions bash > ~/.local/share/bash-completion/completions/tdcim-plant-sim`; the Debian package installs them)'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "man" -d 'Print the man page (roff) to stdout (the Debian package installs it)'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "offline" -d 'Run one controller on a scenario, in one process, as fast as the CPU allows'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "compare" -d 'Run TDC and TDCIM with the scenario\'s gains and print the Table III analogue'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "tune" -d 'Search per-joint Mbar minimising the maximum tracking error inside the stable region'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "inertia" -d 'Print each joint\'s inertia range `[min, max]` of M_jj over the workspace (a tdcimd joint\'s `inertia_kg_m2`) and the scenario\'s Mbar against it'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "serve" -d 'Serve the scenario\'s plant over iceoryx2 shared memory to tdcimd (exit: SIGTERM/SIGINT)'
complete -c tdcim-plant-sim -n "__fish_tdcim_plant_sim_using_subcommand help; and not __fish_seen_subcommand_from completions man offline compare tune inertia serve help" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
