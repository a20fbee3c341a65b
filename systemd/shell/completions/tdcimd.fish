# Print an optspec for argparse to handle cmd's options that are independent of any subcommand.
function __fish_tdcimd_global_optspecs
    string join \n config= lockstep trajectory= controller= instance= telemetry-csv= no-autostart h/help V/version
end

function __fish_tdcimd_needs_command
    # Figure out if the current invocation already has a command.
    set -l cmd (commandline -opc)
    set -e cmd[1]
    argparse -s (__fish_tdcimd_global_optspecs) -- $cmd 2>/dev/null
    or return
    if set -q argv[1]
        # Also print the command, so this can be used to figure out what it is.
        echo $argv[1]
        return 1
    end
    return 0
end

function __fish_tdcimd_using_subcommand
    set -l cmd (__fish_tdcimd_needs_command)
    test -z "$cmd"
    and return 1
    contains -- $cmd[1] $argv
end

complete -c tdcimd -n "__fish_tdcimd_needs_command" -l config -d 'Configuration file' -r -F
complete -c tdcimd -n "__fish_tdcimd_needs_command" -l trajectory -d 'Run the [trajectory] of this plant-sim scenario, with its [controller] gains' -r -F
complete -c tdcimd -n "__fish_tdcimd_needs_command" -l controller -d 'Controller kind (overrides the config\'s controller.kind): tdc, tdcim or pd' -r
complete -c tdcimd -n "__fish_tdcimd_needs_command" -l instance -d 'Service prefix (overrides backend.instance; also from $TDCIM_INSTANCE)' -r
complete -c tdcimd -n "__fish_tdcimd_needs_command" -l telemetry-csv -d 'Write every telemetry record to this CSV file (from the gateway thread)' -r -F
complete -c tdcimd -n "__fish_tdcimd_needs_command" -l lockstep -d 'Lockstep with the plant\'s simulated clock: no sleeping, one period per command'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -l no-autostart -d 'With --trajectory: load it but wait for a Start request instead of starting at once'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -s h -l help -d 'Print help'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -s V -l version -d 'Print version'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -f -a "completions" -d 'Print shell completions to stdout (e.g. `tdcimd completions bash > ~/.local/share/bash-completion/completions/tdcimd`; the Debian package installs them)'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -f -a "man" -d 'Print the man page (roff) to stdout (the Debian package installs it)'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -f -a "check-config" -d 'Validate a configuration file and exit (0: valid)'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -f -a "doctor" -d 'Preflight of this machine for real-time control: kernel, rlimits, isolated CPUs, CPU governor, cpu_dma_latency, CAN interfaces, the systemd unit. Exit 0 when nothing fails'
complete -c tdcimd -n "__fish_tdcimd_needs_command" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand completions" -s h -l help -d 'Print help'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand man" -s h -l help -d 'Print help'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand check-config" -s h -l help -d 'Print help'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand doctor" -l config -d 'Also check this configuration\'s settings (CAN interface, CPU, priority)' -r -F
complete -c tdcimd -n "__fish_tdcimd_using_subcommand doctor" -l json -d 'Print the checks as JSON'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand doctor" -s h -l help -d 'Print help'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand help; and not __fish_seen_subcommand_from completions man check-config doctor help" -f -a "completions" -d 'Print shell completions to stdout (e.g. `tdcimd completions bash > ~/.local/share/bash-completion/completions/tdcimd`; the Debian package installs them)'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand help; and not __fish_seen_subcommand_from completions man check-config doctor help" -f -a "man" -d 'Print the man page (roff) to stdout (the Debian package installs it)'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand help; and not __fish_seen_subcommand_from completions man check-config doctor help" -f -a "check-config" -d 'Validate a configuration file and exit (0: valid)'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand help; and not __fish_seen_subcommand_from completions man check-config doctor help" -f -a "doctor" -d 'Preflight of this machine for real-time control: kernel, rlimits, isolated CPUs, CPU governor, cpu_dma_latency, CAN interfaces, the systemd unit. Exit 0 when nothing fails'
complete -c tdcimd -n "__fish_tdcimd_using_subcommand help; and not __fish_seen_subcommand_from completions man check-config doctor help" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
