//! `tdcimd doctor [--json]`: a preflight of the machine for real-time control — PREEMPT_RT
//! kernel, RLIMIT_RTPRIO and RLIMIT_MEMLOCK, isolated CPUs, frequency governor,
//! `/dev/cpu_dma_latency`, CAN interfaces, the systemd unit's settings and the tdcim user,
//! group and shared-memory directory. Every check says pass, warn, fail or skip and, when it is
//! not a pass, exactly what to change.
//!
//! The module is split in two: [`Machine::probe`] reads the machine (files under `/proc`,
//! `/sys`, `/dev`, `/etc`, `getrlimit`, `ip -details -json link show`, `systemctl show`), and
//! [`evaluate`] turns a [`Machine`] plus the daemon's [`Settings`] into [`Check`]s without any
//! I/O, so the parsing and the verdicts are unit-tested on sample text.

use std::collections::BTreeMap;
use std::fmt;
use std::io::Write;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Default configuration file, the same as the daemon's.
const DEFAULT_CONFIG_PATH: &str = "/etc/tdcim/tdcimd.toml";
/// The iceoryx2 root path shared by daemon, plant simulator and clients.
const SHM_ROOT_DIR: &str = "/run/tdcim";
/// The service user and group.
const TDCIM_USER: &str = "tdcim";
/// The systemd unit of the daemon.
const UNIT_NAME: &str = "tdcimd.service";
/// Memory the daemon locks (code, stacks, histograms, rings, shared memory), bytes: a finite
/// RLIMIT_MEMLOCK below this is a failure. Generous on purpose; `infinity` is the advice.
const MEMLOCK_NEEDED_BYTES: u64 = 512 * 1024 * 1024;
/// `ARPHRD_CAN` in `/sys/class/net/<if>/type`.
const ARPHRD_CAN: u32 = 280;
/// Capability bit of `CAP_IPC_LOCK` in `/proc/self/status` `CapEff`.
const CAP_IPC_LOCK_BIT: u32 = 14;
/// Capability bit of `CAP_SYS_NICE` in `/proc/self/status` `CapEff`.
const CAP_SYS_NICE_BIT: u32 = 23;

/// The verdict of one check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Status {
    /// Fine for real-time control.
    Pass,
    /// Works, but worse latency or a risk; the fix is advised.
    Warn,
    /// Real-time control will not work as configured; the fix is required.
    Fail,
    /// Not applicable here (for example no systemd, or no CAN backend).
    Skip,
}

impl Status {
    /// Lower-case name, as printed and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Pass => "pass",
            Status::Warn => "warn",
            Status::Fail => "fail",
            Status::Skip => "skip",
        }
    }
}

impl fmt::Display for Status {
    fn fmt(&self, formatter: &mut fmt::Formatter<'_>) -> fmt::Result {
        formatter.write_str(self.as_str())
    }
}

/// The result of one check.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Check {
    /// Stable dotted identifier, e.g. `kernel.preempt_rt`.
    pub name: &'static str,
    /// The verdict.
    pub status: Status,
    /// What was found.
    pub detail: String,
    /// What to change (an exact command or setting); empty on a pass.
    pub fix: String,
}

impl Check {
    fn new(
        name: &'static str,
        status: Status,
        detail: impl Into<String>,
        fix: impl Into<String>,
    ) -> Check {
        Check {
            name,
            status,
            detail: detail.into(),
            fix: fix.into(),
        }
    }
    fn pass(name: &'static str, detail: impl Into<String>) -> Check {
        Check::new(name, Status::Pass, detail, "")
    }
    fn skip(name: &'static str, detail: impl Into<String>) -> Check {
        Check::new(name, Status::Skip, detail, "")
    }
}

/// What the daemon is configured to do, as far as the checks need it (from `tdcimd.toml`).
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The file read, or `None` when the defaults are used.
    pub source: Option<PathBuf>,
    /// A problem reading the file (it is then replaced by the defaults).
    pub error: Option<String>,
    /// `rt.priority`, SCHED_FIFO priority.
    pub priority: u64,
    /// `rt.cpu`, the CPU the RT thread is pinned to.
    pub cpu: Option<usize>,
    /// `rt.lock_memory`.
    pub lock_memory: bool,
    /// `rt.cpu_dma_latency`.
    pub cpu_dma_latency: bool,
    /// `rt.require_rt`: shortcomings that would only degrade latency become failures.
    pub require_rt: bool,
    /// `backend.kind` (`"iceoryx2"` or `"can"`).
    pub backend: String,
    /// CAN interface of the drives (`backend.interface` or `can.interface`; `can0` by default).
    pub can_interface: String,
    /// Expected CAN bit rate, bit/s (`backend.bitrate` or `can.bitrate`; 1 Mbit/s by default).
    pub can_bitrate_bit_s: u64,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings {
            source: None,
            error: None,
            priority: 80,
            cpu: None,
            lock_memory: true,
            cpu_dma_latency: true,
            require_rt: false,
            backend: "iceoryx2".to_string(),
            can_interface: "can0".to_string(),
            can_bitrate_bit_s: 1_000_000,
        }
    }
}

impl Settings {
    /// Reads the keys the checks need from a daemon configuration file, leniently: unknown
    /// keys are ignored (the daemon's own `check-config` validates the file), missing keys
    /// take the daemon's defaults.
    pub fn from_toml(path: Option<&Path>, text: &str) -> Settings {
        let mut settings = Settings {
            source: path.map(Path::to_path_buf),
            ..Settings::default()
        };
        let table: toml::Table = match text.parse() {
            Ok(table) => table,
            Err(error) => {
                settings.error = Some(error.to_string().trim_end().to_string());
                return settings;
            }
        };
        let section = |name: &str| table.get(name).and_then(toml::Value::as_table);
        if let Some(rt) = section("rt") {
            if let Some(priority) = rt.get("priority").and_then(toml::Value::as_integer) {
                settings.priority = u64::try_from(priority).unwrap_or(0);
            }
            settings.cpu = rt
                .get("cpu")
                .and_then(toml::Value::as_integer)
                .and_then(|cpu| usize::try_from(cpu).ok());
            let flag = |key: &str, default: bool| {
                rt.get(key)
                    .and_then(toml::Value::as_bool)
                    .unwrap_or(default)
            };
            settings.lock_memory = flag("lock_memory", true);
            settings.cpu_dma_latency = flag("cpu_dma_latency", true);
            settings.require_rt = flag("require_rt", false);
        }
        for name in ["backend", "can"] {
            let Some(table) = section(name) else { continue };
            if name == "backend"
                && let Some(kind) = table.get("kind").and_then(toml::Value::as_str)
            {
                settings.backend = kind.to_string();
            }
            if let Some(interface) = table.get("interface").and_then(toml::Value::as_str) {
                settings.can_interface = interface.to_string();
            }
            if let Some(bitrate) = table.get("bitrate").and_then(toml::Value::as_integer) {
                settings.can_bitrate_bit_s = u64::try_from(bitrate).unwrap_or(0);
            }
        }
        settings
    }

    /// Reads `path`, or the default configuration file when `None`; a missing default file
    /// gives the defaults, a missing explicit file an error noted in [`Settings::error`].
    pub fn load(path: Option<&Path>) -> Settings {
        let explicit = path.is_some();
        let path = path.unwrap_or(Path::new(DEFAULT_CONFIG_PATH));
        match std::fs::read_to_string(path) {
            Ok(text) => Settings::from_toml(Some(path), &text),
            Err(error) if !explicit && error.kind() == std::io::ErrorKind::NotFound => {
                Settings::default()
            }
            Err(error) => Settings {
                source: Some(path.to_path_buf()),
                error: Some(format!("cannot read the file: {error}")),
                ..Settings::default()
            },
        }
    }
}

/// Access to `/dev/cpu_dma_latency` by this process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceAccess {
    /// The node does not exist.
    Missing,
    /// Opened for writing.
    Writable,
    /// Could not be opened for writing.
    Denied {
        /// Owner user name (or uid).
        owner: String,
        /// Group name (or gid).
        group: String,
        /// Permission bits.
        mode: u32,
    },
}

/// One CAN network interface as seen in `/sys/class/net` and `ip -details -json link show`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CanLink {
    /// Interface name.
    pub name: String,
    /// `/sys/class/net/<if>/operstate` (or `ip`'s `operstate`): `up`, `down`, `unknown`...
    pub operstate: String,
    /// `linkinfo.info_kind`: `can` for a controller, `vcan` for a virtual bus.
    pub kind: String,
    /// CAN controller state (`ERROR-ACTIVE`, `ERROR-WARNING`, `ERROR-PASSIVE`, `BUS-OFF`,
    /// `STOPPED`), when the driver reports one.
    pub can_state: Option<String>,
    /// Configured bit rate, bit/s.
    pub bitrate_bit_s: Option<u64>,
    /// Automatic bus-off restart delay, ms (0: off).
    pub restart_ms: Option<u64>,
    /// Interface flags (`UP`, `LOWER_UP`, ...).
    pub flags: Vec<String>,
}

/// Everything the checks look at, as read from the machine (or given by a test).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Machine {
    /// `/sys/kernel/realtime` (`1` on PREEMPT_RT).
    pub realtime_flag: Option<String>,
    /// `uname -v` (`/proc/sys/kernel/version`).
    pub kernel_version: Option<String>,
    /// `uname -r` (`/proc/sys/kernel/osrelease`).
    pub kernel_release: Option<String>,
    /// `/proc/cmdline`.
    pub cmdline: Option<String>,
    /// `/sys/devices/system/cpu/isolated`.
    pub isolated: Option<String>,
    /// Number of online CPUs.
    pub n_cpus: usize,
    /// `scaling_governor` per CPU that has one.
    pub governors: Vec<(usize, String)>,
    /// Soft and hard RLIMIT_RTPRIO of this process.
    pub rtprio: Option<(u64, u64)>,
    /// Soft and hard RLIMIT_MEMLOCK of this process, bytes (`u64::MAX`: infinity).
    pub memlock: Option<(u64, u64)>,
    /// `CapEff` of this process.
    pub cap_eff: Option<u64>,
    /// Access to `/dev/cpu_dma_latency`.
    pub dma_latency: Option<DeviceAccess>,
    /// Names of the CAN interfaces (`type` 280) in `/sys/class/net`, with their `operstate`.
    pub sys_can_links: Vec<(String, String)>,
    /// Output of `ip -details -json link show`, when `ip` is there and supports JSON.
    pub ip_json: Option<String>,
    /// systemd is the running init (`/run/systemd/system` exists).
    pub systemd_running: bool,
    /// Output of `systemctl show tdcimd.service -p ...`.
    pub unit_show: Option<String>,
    /// `/etc/passwd` has the tdcim user.
    pub user_exists: bool,
    /// Members of group tdcim, when the group exists.
    pub group_members: Option<Vec<String>>,
    /// Name of the user running the doctor, and whether it is in group tdcim.
    pub invoking_user: Option<(String, bool)>,
    /// Owner, group and mode of the shared-memory root directory, when it exists.
    pub shm_root: Option<(String, String, u32)>,
}

fn read_trimmed(path: impl AsRef<Path>) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|text| text.trim().to_string())
}

fn run_command(program: &str, args: &[&str]) -> Option<String> {
    let output = Command::new(program).args(args).output().ok()?;
    output
        .status
        .success()
        .then(|| String::from_utf8_lossy(&output.stdout).into_owned())
}

/// Parses `/etc/passwd` or `/etc/group` into name → fields.
fn parse_colon_file(text: &str) -> BTreeMap<String, Vec<String>> {
    text.lines()
        .filter(|line| !line.starts_with('#'))
        .filter_map(|line| {
            let mut fields = line.split(':').map(str::to_string);
            let name = fields.next().filter(|name| !name.is_empty())?;
            Some((name, fields.collect()))
        })
        .collect()
}

/// Name of a uid or gid from a parsed passwd/group file (field 1 is the id).
fn id_name(entries: &BTreeMap<String, Vec<String>>, id: u32) -> String {
    entries
        .iter()
        .find(|(_, fields)| fields.get(1).is_some_and(|field| field == &id.to_string()))
        .map(|(name, _)| name.clone())
        .unwrap_or_else(|| id.to_string())
}

fn limit_pair(resource: nix::sys::resource::Resource) -> Option<(u64, u64)> {
    nix::sys::resource::getrlimit(resource)
        .ok()
        .map(|(soft, hard)| {
            let widen = |value: nix::libc::rlim_t| {
                if value == nix::libc::RLIM_INFINITY {
                    u64::MAX
                } else {
                    value
                }
            };
            (widen(soft), widen(hard))
        })
}

impl Machine {
    /// Reads this machine. Never fails: whatever cannot be read stays `None` or empty and the
    /// corresponding check says so.
    pub fn probe() -> Machine {
        let passwd = std::fs::read_to_string("/etc/passwd")
            .map(|text| parse_colon_file(&text))
            .unwrap_or_default();
        let groups = std::fs::read_to_string("/etc/group")
            .map(|text| parse_colon_file(&text))
            .unwrap_or_default();
        let group_members = groups.get(TDCIM_USER).map(|fields| {
            fields
                .get(2)
                .map(|list| parse_member_list(list))
                .unwrap_or_default()
        });

        let n_cpus = std::thread::available_parallelism()
            .map(usize::from)
            .unwrap_or(0);
        let mut governors = Vec::new();
        if let Ok(entries) = std::fs::read_dir("/sys/devices/system/cpu") {
            for entry in entries.flatten() {
                let file_name = entry.file_name();
                let Some(cpu) = file_name
                    .to_str()
                    .and_then(|name| name.strip_prefix("cpu"))
                    .and_then(|n| n.parse::<usize>().ok())
                else {
                    continue;
                };
                if let Some(governor) = read_trimmed(entry.path().join("cpufreq/scaling_governor"))
                {
                    governors.push((cpu, governor));
                }
            }
        }
        governors.sort();

        let cap_eff = std::fs::read_to_string("/proc/self/status")
            .ok()
            .and_then(|text| parse_cap_eff(&text));

        let dma_path = Path::new("/dev/cpu_dma_latency");
        let dma_latency = match std::fs::metadata(dma_path) {
            Err(_) => DeviceAccess::Missing,
            // Opening alone places no PM QoS request; only a write does. Closed at once.
            Ok(metadata) => match std::fs::OpenOptions::new().write(true).open(dma_path) {
                Ok(_) => DeviceAccess::Writable,
                Err(_) => DeviceAccess::Denied {
                    owner: id_name(&passwd, metadata.uid()),
                    group: id_name(&groups, metadata.gid()),
                    mode: metadata.permissions().mode() & 0o7777,
                },
            },
        };

        let mut sys_can_links = Vec::new();
        if let Ok(entries) = std::fs::read_dir("/sys/class/net") {
            for entry in entries.flatten() {
                let is_can = read_trimmed(entry.path().join("type"))
                    .and_then(|t| t.parse::<u32>().ok())
                    == Some(ARPHRD_CAN);
                if is_can {
                    let operstate =
                        read_trimmed(entry.path().join("operstate")).unwrap_or_default();
                    sys_can_links
                        .push((entry.file_name().to_string_lossy().into_owned(), operstate));
                }
            }
        }
        sys_can_links.sort();
        let ip_json = if sys_can_links.is_empty() {
            None
        } else {
            run_command("ip", &["-details", "-json", "link", "show"])
        };

        let systemd_running = Path::new("/run/systemd/system").is_dir();
        let unit_show = if systemd_running {
            run_command(
                "systemctl",
                &["show", UNIT_NAME, "--no-pager", "-p", UNIT_PROPERTIES],
            )
        } else {
            None
        };

        let uid = nix::unistd::Uid::current().as_raw();
        let invoking_user = {
            let name = id_name(&passwd, uid);
            let primary_gid = passwd.get(&name).and_then(|fields| fields.get(2)).cloned();
            let tdcim_gid = groups
                .get(TDCIM_USER)
                .and_then(|fields| fields.get(1))
                .cloned();
            let in_group = group_members
                .as_ref()
                .is_some_and(|members| members.contains(&name))
                || (primary_gid.is_some() && primary_gid == tdcim_gid)
                || uid == 0;
            Some((name, in_group))
        };

        let shm_root = std::fs::metadata(SHM_ROOT_DIR).ok().map(|metadata| {
            (
                id_name(&passwd, metadata.uid()),
                id_name(&groups, metadata.gid()),
                metadata.permissions().mode() & 0o7777,
            )
        });

        Machine {
            realtime_flag: read_trimmed("/sys/kernel/realtime"),
            kernel_version: read_trimmed("/proc/sys/kernel/version"),
            kernel_release: read_trimmed("/proc/sys/kernel/osrelease"),
            cmdline: read_trimmed("/proc/cmdline"),
            isolated: read_trimmed("/sys/devices/system/cpu/isolated"),
            n_cpus,
            governors,
            rtprio: limit_pair(nix::sys::resource::Resource::RLIMIT_RTPRIO),
            memlock: limit_pair(nix::sys::resource::Resource::RLIMIT_MEMLOCK),
            cap_eff,
            dma_latency: Some(dma_latency),
            sys_can_links,
            ip_json,
            systemd_running,
            unit_show,
            user_exists: passwd.contains_key(TDCIM_USER),
            group_members,
            invoking_user,
            shm_root,
        }
    }
}

/// The unit properties `systemctl show` is asked for.
const UNIT_PROPERTIES: &str = "LoadState,ActiveState,SubState,UnitFileState,Type,User,Group,LimitRTPRIO,LimitMEMLOCK,AmbientCapabilities,CapabilityBoundingSet,RemoveIPC,WatchdogUSec,Restart,NRestarts";

fn parse_member_list(list: &str) -> Vec<String> {
    list.split(',')
        .map(str::trim)
        .filter(|name| !name.is_empty())
        .map(str::to_string)
        .collect()
}

/// `CapEff` from `/proc/<pid>/status`.
pub fn parse_cap_eff(status: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|line| line.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
}

/// Parses a kernel CPU list (`0-2,5,7-8`) into sorted CPU numbers; `None` if malformed.
pub fn parse_cpu_list(list: &str) -> Option<Vec<usize>> {
    let mut cpus = Vec::new();
    for part in list
        .trim()
        .split(',')
        .map(str::trim)
        .filter(|part| !part.is_empty())
    {
        // A `N-M:G/S` group suffix (used-group/group-size) is rare; take it as its range.
        let range = part.split(':').next().unwrap_or(part);
        match range.split_once('-') {
            Some((first, last)) => {
                let (first, last) = (first.parse::<usize>().ok()?, last.parse::<usize>().ok()?);
                if first > last || last - first > 4096 {
                    return None;
                }
                cpus.extend(first..=last);
            }
            None => cpus.push(range.parse().ok()?),
        }
    }
    cpus.sort_unstable();
    cpus.dedup();
    Some(cpus)
}

/// CPU isolation requested on the kernel command line.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CmdlineIsolation {
    /// CPUs in `isolcpus=` (flags such as `managed_irq,domain` stripped).
    pub isolcpus: Vec<usize>,
    /// The `isolcpus=` flags (`domain`, `managed_irq`, `nohz`...).
    pub isolcpus_flags: Vec<String>,
    /// CPUs in `nohz_full=`.
    pub nohz_full: Vec<usize>,
    /// CPUs in `rcu_nocbs=`.
    pub rcu_nocbs: Vec<usize>,
    /// `irqaffinity=` CPUs, when given.
    pub irqaffinity: Option<Vec<usize>>,
    /// `preempt=` value, when given (`full` on PREEMPT_DYNAMIC kernels).
    pub preempt: Option<String>,
}

/// Parses the isolation-related parameters of a kernel command line (`/proc/cmdline`).
pub fn parse_cmdline(cmdline: &str) -> CmdlineIsolation {
    let mut isolation = CmdlineIsolation::default();
    for word in cmdline.split_whitespace() {
        let Some((key, value)) = word.split_once('=') else {
            continue;
        };
        let value = value.trim_matches('"');
        match key {
            "isolcpus" => {
                // `isolcpus=[flag,...,]cpu-list`: the flags are words, the list starts at the
                // first item that begins with a digit.
                let items: Vec<&str> = value.split(',').collect();
                let first_cpu = items
                    .iter()
                    .position(|item| item.starts_with(|c: char| c.is_ascii_digit()))
                    .unwrap_or(items.len());
                isolation.isolcpus_flags = items[..first_cpu]
                    .iter()
                    .map(|flag| flag.to_string())
                    .collect();
                isolation.isolcpus =
                    parse_cpu_list(&items[first_cpu..].join(",")).unwrap_or_default();
            }
            "nohz_full" => isolation.nohz_full = parse_cpu_list(value).unwrap_or_default(),
            "rcu_nocbs" => isolation.rcu_nocbs = parse_cpu_list(value).unwrap_or_default(),
            "irqaffinity" => isolation.irqaffinity = parse_cpu_list(value),
            "preempt" => isolation.preempt = Some(value.to_string()),
            _ => {}
        }
    }
    isolation
}

/// Parses `ip -details -json link show` output into its CAN interfaces (`link_type` `can`).
pub fn parse_ip_links(json: &str) -> Result<Vec<CanLink>, String> {
    let value: serde_json::Value = serde_json::from_str(json).map_err(|error| error.to_string())?;
    let links = value.as_array().ok_or("expected a JSON array of links")?;
    let text = |value: &serde_json::Value, key: &str| {
        value
            .get(key)
            .and_then(serde_json::Value::as_str)
            .map(str::to_string)
    };
    let mut can_links = Vec::new();
    for link in links {
        if text(link, "link_type").as_deref() != Some("can") {
            continue;
        }
        let info = link.get("linkinfo");
        let data = info.and_then(|info| info.get("info_data"));
        can_links.push(CanLink {
            name: text(link, "ifname").unwrap_or_default(),
            operstate: text(link, "operstate").unwrap_or_default().to_lowercase(),
            kind: info
                .and_then(|info| text(info, "info_kind"))
                .unwrap_or_default(),
            can_state: data.and_then(|data| text(data, "state")),
            bitrate_bit_s: data
                .and_then(|data| data.get("bittiming"))
                .and_then(|timing| timing.get("bitrate"))
                .and_then(serde_json::Value::as_u64),
            restart_ms: data
                .and_then(|data| data.get("restart_ms"))
                .and_then(serde_json::Value::as_u64),
            flags: link
                .get("flags")
                .and_then(serde_json::Value::as_array)
                .map(|flags| {
                    flags
                        .iter()
                        .filter_map(|flag| flag.as_str().map(str::to_string))
                        .collect()
                })
                .unwrap_or_default(),
        });
    }
    Ok(can_links)
}

/// Parses `systemctl show` output (`Key=value` lines).
pub fn parse_systemctl_show(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter_map(|line| line.split_once('='))
        .map(|(key, value)| (key.to_string(), value.to_string()))
        .collect()
}

/// Parses a systemd resource limit as `systemctl show` prints it: `infinity` or a number.
fn parse_unit_limit(value: &str) -> Option<u64> {
    let value = value.trim();
    if value == "infinity" {
        Some(u64::MAX)
    } else {
        value.parse().ok()
    }
}

fn format_bytes(bytes: u64) -> String {
    if bytes == u64::MAX {
        "unlimited".to_string()
    } else if bytes >= 1 << 20 {
        format!("{} MiB", bytes >> 20)
    } else {
        format!("{} KiB", bytes >> 10)
    }
}

/// Runs every check on `machine` for a daemon configured as `settings`. No I/O.
pub fn evaluate(machine: &Machine, settings: &Settings) -> Vec<Check> {
    // A shortcoming that only costs latency is a failure when the configuration demands RT.
    let rt_miss = if settings.require_rt {
        Status::Fail
    } else {
        Status::Warn
    };
    let mut checks = Vec::new();

    checks.push(match (&settings.source, &settings.error) {
        (_, Some(error)) => Check::new(
            "config",
            Status::Fail,
            format!(
                "{}: {error}; the checks below use the defaults",
                settings.source.as_deref().unwrap_or(Path::new(DEFAULT_CONFIG_PATH)).display()
            ),
            format!("fix the file; `tdcimd check-config {DEFAULT_CONFIG_PATH}` names the key"),
        ),
        (Some(path), None) => Check::pass(
            "config",
            format!("{} (rt.priority {}, backend {})", path.display(), settings.priority, settings.backend),
        ),
        (None, None) => Check::new(
            "config",
            Status::Warn,
            format!("{DEFAULT_CONFIG_PATH} not found; checking against the defaults"),
            format!("cp /usr/share/doc/tdcimd/tdcimd.toml.example {DEFAULT_CONFIG_PATH} and edit the joints"),
        ),
    });

    checks.push(check_kernel(machine, rt_miss));
    checks.push(check_rtprio(machine, settings));
    checks.push(check_memlock(machine, settings));
    checks.push(check_isolation(machine, settings, rt_miss));
    checks.push(check_governor(machine, rt_miss));
    checks.push(check_dma_latency(machine, settings, rt_miss));
    checks.extend(check_can(machine, settings));
    checks.extend(check_unit(machine, settings));
    checks.extend(check_access(machine));
    checks
}

fn check_kernel(machine: &Machine, rt_miss: Status) -> Check {
    const NAME: &str = "kernel.preempt_rt";
    let version = machine.kernel_version.as_deref().unwrap_or("");
    let release = machine.kernel_release.as_deref().unwrap_or("?");
    let described = format!("{release} ({version})");
    let fix = "boot a PREEMPT_RT kernel: apt install linux-image-rt-amd64 (Debian) and select it in GRUB; \
               mainline >= 6.12 with CONFIG_PREEMPT_RT=y works too";
    if machine.realtime_flag.as_deref() == Some("1") || version.contains("PREEMPT_RT") {
        Check::pass(NAME, format!("PREEMPT_RT: {described}"))
    } else if version.contains("PREEMPT_DYNAMIC")
        || version.contains("PREEMPT ")
        || version.ends_with("PREEMPT")
    {
        Check::new(
            NAME,
            rt_miss,
            format!("preemptible but not PREEMPT_RT: {described}; latency has no bound"),
            fix,
        )
    } else {
        Check::new(
            NAME,
            rt_miss,
            format!("not a real-time kernel: {described}"),
            fix,
        )
    }
}

fn has_cap(machine: &Machine, bit: u32) -> bool {
    machine.cap_eff.is_some_and(|caps| caps & (1 << bit) != 0)
}

fn check_rtprio(machine: &Machine, settings: &Settings) -> Check {
    const NAME: &str = "rlimit.rtprio";
    let fix = "run tdcimd from tdcimd.service (LimitRTPRIO=90, CAP_SYS_NICE); for a shell: \
               echo '@tdcim - rtprio 90' > /etc/security/limits.d/tdcim.conf and log in again";
    if has_cap(machine, CAP_SYS_NICE_BIT) {
        return Check::pass(
            NAME,
            "this process has CAP_SYS_NICE: any SCHED_FIFO priority",
        );
    }
    match machine.rtprio {
        None => Check::new(NAME, Status::Warn, "getrlimit(RLIMIT_RTPRIO) failed", fix),
        Some((soft, _)) if soft >= settings.priority => Check::pass(
            NAME,
            format!("RLIMIT_RTPRIO {soft} >= rt.priority {}", settings.priority),
        ),
        Some((soft, hard)) => Check::new(
            NAME,
            Status::Fail,
            format!(
                "RLIMIT_RTPRIO {soft} (hard {hard}) < rt.priority {} and no CAP_SYS_NICE: \
                 SCHED_FIFO would be refused (this shell; the unit sets its own)",
                settings.priority
            ),
            fix,
        ),
    }
}

fn check_memlock(machine: &Machine, settings: &Settings) -> Check {
    const NAME: &str = "rlimit.memlock";
    if !settings.lock_memory {
        return Check::new(
            NAME,
            Status::Warn,
            "rt.lock_memory = false: page faults can stall the loop",
            "set rt.lock_memory = true",
        );
    }
    let fix = "run tdcimd from tdcimd.service (LimitMEMLOCK=infinity, CAP_IPC_LOCK); for a shell: \
               echo '@tdcim - memlock unlimited' >> /etc/security/limits.d/tdcim.conf";
    if has_cap(machine, CAP_IPC_LOCK_BIT) {
        return Check::pass(
            NAME,
            "this process has CAP_IPC_LOCK: mlockall is not limited",
        );
    }
    match machine.memlock {
        None => Check::new(NAME, Status::Warn, "getrlimit(RLIMIT_MEMLOCK) failed", fix),
        Some((soft, _)) if soft >= MEMLOCK_NEEDED_BYTES => {
            Check::pass(NAME, format!("RLIMIT_MEMLOCK {}", format_bytes(soft)))
        }
        Some((soft, _)) => Check::new(
            NAME,
            Status::Fail,
            format!(
                "RLIMIT_MEMLOCK {} < {} and no CAP_IPC_LOCK: mlockall(MCL_CURRENT|MCL_FUTURE) would fail \
                 (this shell; the unit sets its own)",
                format_bytes(soft),
                format_bytes(MEMLOCK_NEEDED_BYTES)
            ),
            fix,
        ),
    }
}

fn check_isolation(machine: &Machine, settings: &Settings, rt_miss: Status) -> Check {
    const NAME: &str = "cpu.isolation";
    let cmdline = parse_cmdline(machine.cmdline.as_deref().unwrap_or(""));
    let isolated = machine
        .isolated
        .as_deref()
        .and_then(parse_cpu_list)
        .unwrap_or_default();
    let isolated = if isolated.is_empty() {
        cmdline.isolcpus.clone()
    } else {
        isolated
    };
    let last_cpu = machine.n_cpus.saturating_sub(1);
    let suggestion = if machine.n_cpus >= 2 {
        let housekeeping = if last_cpu > 1 {
            format!("0-{}", last_cpu - 1)
        } else {
            "0".to_string()
        };
        format!(
            "add `isolcpus=managed_irq,domain,{last_cpu} nohz_full={last_cpu} rcu_nocbs={last_cpu} \
             irqaffinity={housekeeping}` to GRUB_CMDLINE_LINUX in /etc/default/grub, run update-grub, reboot, \
             and set rt.cpu = {last_cpu}"
        )
    } else {
        "a single CPU cannot be isolated; use a machine with at least 2 cores".to_string()
    };
    match settings.cpu {
        None if isolated.is_empty() => Check::new(
            NAME,
            rt_miss,
            "no isolated CPUs and rt.cpu unset: the loop shares CPUs with everything else",
            suggestion,
        ),
        None => Check::new(
            NAME,
            rt_miss,
            format!(
                "CPUs {isolated:?} are isolated but rt.cpu is unset: the loop is not pinned to them"
            ),
            format!(
                "set rt.cpu = {} in {DEFAULT_CONFIG_PATH}",
                isolated[isolated.len() - 1]
            ),
        ),
        Some(cpu) if !isolated.contains(&cpu) => Check::new(
            NAME,
            rt_miss,
            format!("rt.cpu = {cpu} is not isolated (isolated: {isolated:?})"),
            suggestion,
        ),
        Some(cpu) if !cmdline.nohz_full.contains(&cpu) => Check::new(
            NAME,
            Status::Warn,
            format!(
                "rt.cpu = {cpu} is isolated but not in nohz_full= (the tick still interrupts it)"
            ),
            format!("add nohz_full={cpu} rcu_nocbs={cpu} to the kernel command line"),
        ),
        Some(cpu) => Check::pass(NAME, format!("rt.cpu = {cpu} is isolated and nohz_full")),
    }
}

fn check_governor(machine: &Machine, rt_miss: Status) -> Check {
    const NAME: &str = "cpu.governor";
    if machine.governors.is_empty() {
        return Check::pass(
            NAME,
            "no cpufreq driver: the OS does not scale the frequency",
        );
    }
    let slow: Vec<String> = machine
        .governors
        .iter()
        .filter(|(_, governor)| governor != "performance")
        .map(|(cpu, governor)| format!("cpu{cpu}={governor}"))
        .collect();
    if slow.is_empty() {
        Check::pass(
            NAME,
            format!("performance on all {} CPUs", machine.governors.len()),
        )
    } else {
        Check::new(
            NAME,
            rt_miss,
            format!("not `performance`: {}", slow.join(" ")),
            "cpupower frequency-set -g performance (package linux-cpupower), or \
             echo performance | tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor; \
             make it permanent with a systemd unit or cpufrequtils",
        )
    }
}

fn check_dma_latency(machine: &Machine, settings: &Settings, rt_miss: Status) -> Check {
    const NAME: &str = "cpu_dma_latency";
    if !settings.cpu_dma_latency {
        return Check::skip(NAME, "rt.cpu_dma_latency = false");
    }
    let fix = "install the udev rule /usr/lib/udev/rules.d/60-tdcim.rules (package tdcimd), then \
               udevadm control --reload && udevadm trigger /dev/cpu_dma_latency; run as user tdcim or a group member";
    match &machine.dma_latency {
        None => Check::skip(NAME, "not probed"),
        Some(DeviceAccess::Writable) => Check::pass(NAME, "/dev/cpu_dma_latency is writable"),
        Some(DeviceAccess::Missing) => Check::new(
            NAME,
            rt_miss,
            "/dev/cpu_dma_latency does not exist (kernel without PM QoS?)",
            "use a kernel with CONFIG_PM (Debian's are); in a container, pass the device through",
        ),
        Some(DeviceAccess::Denied { owner, group, mode }) => {
            let group_ok = group == TDCIM_USER && mode & 0o060 == 0o060;
            let detail = format!(
                "/dev/cpu_dma_latency {owner}:{group} {mode:04o} is not writable by this user"
            );
            if group_ok {
                Check::new(
                    NAME,
                    Status::Warn,
                    format!("{detail}; group tdcim may write it, so the daemon (user tdcim) can"),
                    "run the doctor as user tdcim (sudo -u tdcim tdcimd doctor) to check the daemon's view",
                )
            } else {
                Check::new(NAME, rt_miss, detail, fix)
            }
        }
    }
}

fn check_can(machine: &Machine, settings: &Settings) -> Vec<Check> {
    const NAME: &str = "can.interface";
    let uses_can = settings.backend == "can";
    let mut links = match machine.ip_json.as_deref().map(parse_ip_links) {
        Some(Ok(links)) => links,
        Some(Err(_)) | None => Vec::new(),
    };
    // Interfaces in /sys that `ip` did not report (no `ip`, or no JSON support).
    for (name, operstate) in &machine.sys_can_links {
        if !links.iter().any(|link| &link.name == name) {
            links.push(CanLink {
                name: name.clone(),
                operstate: operstate.clone(),
                ..CanLink::default()
            });
        }
    }
    if links.is_empty() {
        return vec![if uses_can {
            Check::new(
                NAME,
                Status::Fail,
                format!(
                    "backend.kind = \"can\" but there is no CAN interface ({} expected)",
                    settings.can_interface
                ),
                "plug in the CAN adapter and load its driver (ip link show; dmesg | grep -i can)",
            )
        } else {
            Check::skip(NAME, "no CAN interface, and the backend is not CAN")
        }];
    }
    if uses_can && !links.iter().any(|link| link.name == settings.can_interface) {
        let names: Vec<&str> = links.iter().map(|link| link.name.as_str()).collect();
        return vec![Check::new(
            NAME,
            Status::Fail,
            format!(
                "{} not found (CAN interfaces: {})",
                settings.can_interface,
                names.join(", ")
            ),
            "set backend.interface to one of them, or rename the adapter with a .link file",
        )];
    }
    links
        .iter()
        .filter(|link| !uses_can || link.name == settings.can_interface)
        .map(|link| evaluate_can_link(link, settings, uses_can))
        .collect()
}

/// The verdict on one CAN interface. Without the CAN backend a problem is only a warning.
pub fn evaluate_can_link(link: &CanLink, settings: &Settings, uses_can: bool) -> Check {
    const NAME: &str = "can.interface";
    let bad = if uses_can { Status::Fail } else { Status::Warn };
    let name = &link.name;
    let network_file =
        "/etc/systemd/network/80-tdcim-can0.network ([CAN] BitRate=1M, RestartSec=100ms)";
    let is_up = link.operstate == "up" || link.flags.iter().any(|flag| flag == "UP");
    if !is_up {
        return Check::new(
            NAME,
            bad,
            format!(
                "{name} is {}",
                if link.operstate.is_empty() {
                    "down"
                } else {
                    &link.operstate
                }
            ),
            format!(
                "ip link set {name} up type can bitrate {} restart-ms 100, or install {network_file}",
                settings.can_bitrate_bit_s
            ),
        );
    }
    if link.kind == "vcan" {
        return Check::pass(
            NAME,
            format!("{name} is a virtual CAN bus (vcan), up; no bit rate"),
        );
    }
    if let Some(state) = link.can_state.as_deref()
        && state != "ERROR-ACTIVE"
    {
        return Check::new(
            NAME,
            if state == "ERROR-WARNING" {
                Status::Warn
            } else {
                bad
            },
            format!("{name} controller state {state}"),
            format!(
                "check wiring, termination (120 ohm at both ends) and bit rate of every node; \
                 ip -details -statistics link show {name}; a bus-off needs restart-ms (RestartSec=) \
                 or `ip link set {name} type can restart`"
            ),
        );
    }
    match link.bitrate_bit_s {
        None if link.ip_missing() => {
            return Check::new(
                NAME,
                Status::Warn,
                format!("{name} is up; bit rate unknown (`ip -details -json` unavailable)"),
                "apt install iproute2 (ip with JSON output) to let the doctor read the bit rate",
            );
        }
        Some(bitrate) if bitrate != settings.can_bitrate_bit_s => {
            return Check::new(
                NAME,
                bad,
                format!(
                    "{name} runs at {bitrate} bit/s, expected {}",
                    settings.can_bitrate_bit_s
                ),
                format!(
                    "ip link set {name} down; ip link set {name} type can bitrate {} restart-ms 100; \
                     ip link set {name} up (or BitRate= in {network_file})",
                    settings.can_bitrate_bit_s
                ),
            );
        }
        _ => {}
    }
    let bitrate = link
        .bitrate_bit_s
        .map(|rate| format!("{rate} bit/s"))
        .unwrap_or_else(|| "bit rate not reported".into());
    match link.restart_ms {
        Some(0) | None => Check::new(
            NAME,
            Status::Warn,
            format!("{name} up, {bitrate}, but no automatic bus-off restart"),
            format!(
                "ip link set {name} type can restart-ms 100 (or RestartSec=100ms in {network_file})"
            ),
        ),
        Some(restart_ms) => Check::pass(
            NAME,
            format!(
                "{name} up, {}, {bitrate}, bus-off restart after {restart_ms} ms",
                link.can_state.as_deref().unwrap_or("state not reported")
            ),
        ),
    }
}

impl CanLink {
    /// True when the link came from `/sys` only (no `ip -json` record).
    fn ip_missing(&self) -> bool {
        self.kind.is_empty() && self.can_state.is_none() && self.restart_ms.is_none()
    }
}

fn check_unit(machine: &Machine, settings: &Settings) -> Vec<Check> {
    if !machine.systemd_running {
        return vec![Check::skip("unit", "systemd is not the init system here")];
    }
    let Some(show) = machine.unit_show.as_deref() else {
        return vec![Check::new(
            "unit",
            Status::Warn,
            "systemctl show tdcimd.service failed",
            "check that systemctl works (systemctl status)",
        )];
    };
    let props = parse_systemctl_show(show);
    let prop = |key: &str| props.get(key).map(String::as_str).unwrap_or("");
    if prop("LoadState") != "loaded" {
        return vec![Check::new(
            "unit",
            Status::Warn,
            format!(
                "{UNIT_NAME} is {}",
                if prop("LoadState").is_empty() {
                    "unknown"
                } else {
                    prop("LoadState")
                }
            ),
            "install the package (dpkg -i tdcimd_*.deb) or copy systemd/tdcimd.service to /etc/systemd/system/ \
             and systemctl daemon-reload",
        )];
    }
    let edit = |setting: &str| {
        format!("systemctl edit tdcimd: [Service] {setting}; then systemctl restart tdcimd")
    };
    let mut checks = vec![Check::pass(
        "unit",
        format!(
            "{UNIT_NAME} {} ({}/{}), enabled: {}, restarts: {}",
            prop("LoadState"),
            prop("ActiveState"),
            prop("SubState"),
            prop("UnitFileState"),
            if prop("NRestarts").is_empty() {
                "?"
            } else {
                prop("NRestarts")
            }
        ),
    )];
    checks.push(match parse_unit_limit(prop("LimitRTPRIO")) {
        Some(limit) if limit >= settings.priority => Check::pass(
            "unit.limit_rtprio",
            format!("LimitRTPRIO={}", prop("LimitRTPRIO")),
        ),
        _ => Check::new(
            "unit.limit_rtprio",
            Status::Fail,
            format!(
                "LimitRTPRIO={} < rt.priority {}",
                prop("LimitRTPRIO"),
                settings.priority
            ),
            edit("LimitRTPRIO=90"),
        ),
    });
    checks.push(match parse_unit_limit(prop("LimitMEMLOCK")) {
        Some(u64::MAX) => Check::pass("unit.limit_memlock", "LimitMEMLOCK=infinity"),
        _ => Check::new(
            "unit.limit_memlock",
            if settings.lock_memory {
                Status::Fail
            } else {
                Status::Warn
            },
            format!("LimitMEMLOCK={}", prop("LimitMEMLOCK")),
            edit("LimitMEMLOCK=infinity"),
        ),
    });
    let ambient = prop("AmbientCapabilities");
    checks.push(
        if ambient.contains("cap_sys_nice") && ambient.contains("cap_ipc_lock") {
            Check::pass(
                "unit.capabilities",
                format!("AmbientCapabilities={ambient}"),
            )
        } else {
            Check::new(
                "unit.capabilities",
                Status::Fail,
                format!("AmbientCapabilities={ambient}"),
                edit("AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK"),
            )
        },
    );
    checks.push(if prop("RemoveIPC") == "no" {
        Check::pass("unit.remove_ipc", "RemoveIPC=no")
    } else {
        Check::new(
            "unit.remove_ipc",
            Status::Fail,
            format!(
                "RemoveIPC={}: systemd deletes the shared memory of user tdcim on stop",
                prop("RemoveIPC")
            ),
            edit("RemoveIPC=no"),
        )
    });
    let watchdog = prop("WatchdogUSec");
    checks.push(
        if prop("Type") == "notify"
            && !watchdog.is_empty()
            && watchdog != "0"
            && watchdog != "infinity"
        {
            Check::pass(
                "unit.notify_watchdog",
                format!("Type=notify, WatchdogUSec={watchdog}"),
            )
        } else {
            Check::new(
                "unit.notify_watchdog",
                Status::Warn,
                format!(
                    "Type={}, WatchdogUSec={watchdog}: a hung loop would not be restarted",
                    prop("Type")
                ),
                edit("Type=notify and WatchdogSec=2s"),
            )
        },
    );
    checks.push(if prop("User") == TDCIM_USER {
        Check::pass("unit.user", "User=tdcim")
    } else {
        Check::new(
            "unit.user",
            Status::Fail,
            format!(
                "User={}: the daemon must run as tdcim (shared memory is owner-only)",
                prop("User")
            ),
            edit("User=tdcim and Group=tdcim"),
        )
    });
    checks
}

fn check_access(machine: &Machine) -> Vec<Check> {
    let sysusers = "systemd-sysusers /usr/lib/sysusers.d/tdcim.conf (the package does this)";
    let mut checks = vec![if machine.user_exists && machine.group_members.is_some() {
        let members = machine.group_members.as_deref().unwrap_or(&[]);
        Check::pass(
            "access.user",
            format!(
                "user and group tdcim exist; extra members: {}",
                if members.is_empty() {
                    "none".to_string()
                } else {
                    members.join(", ")
                }
            ),
        )
    } else {
        Check::new(
            "access.user",
            Status::Fail,
            "user or group tdcim missing",
            sysusers,
        )
    }];
    if let Some((name, in_group)) = &machine.invoking_user {
        checks.push(if *in_group {
            Check::pass(
                "access.client",
                format!("{name} may use tdcim-client (group tdcim)"),
            )
        } else {
            Check::new(
                "access.client",
                Status::Warn,
                format!("{name} is not in group tdcim: tdcim-client will be refused"),
                format!("usermod -aG tdcim {name}, then log in again"),
            )
        });
    }
    let tmpfiles = "systemd-tmpfiles --create /usr/lib/tmpfiles.d/tdcim.conf (the package does this at install and boot)";
    checks.push(match &machine.shm_root {
        None => Check::new(
            "access.shm_root",
            Status::Fail,
            format!("{SHM_ROOT_DIR} does not exist"),
            tmpfiles,
        ),
        Some((owner, group, mode))
            if owner == TDCIM_USER && group == TDCIM_USER && mode & 0o007 == 0 =>
        {
            Check::pass(
                "access.shm_root",
                format!("{SHM_ROOT_DIR} {owner}:{group} {mode:04o}"),
            )
        }
        Some((owner, group, mode)) => Check::new(
            "access.shm_root",
            Status::Fail,
            format!("{SHM_ROOT_DIR} is {owner}:{group} {mode:04o}, expected tdcim:tdcim 0770"),
            tmpfiles,
        ),
    });
    checks
}

/// Probes this machine and runs every check for the configuration at `config_path` (the
/// default file when `None`).
pub fn checks(config_path: Option<&Path>) -> Vec<Check> {
    evaluate(&Machine::probe(), &Settings::load(config_path))
}

/// Renders the checks as the JSON document `tdcimd doctor --json` prints.
pub fn to_json(checks: &[Check]) -> serde_json::Value {
    let count = |status: Status| checks.iter().filter(|check| check.status == status).count();
    serde_json::json!({
        "ok": count(Status::Fail) == 0,
        "summary": {
            "pass": count(Status::Pass),
            "warn": count(Status::Warn),
            "fail": count(Status::Fail),
            "skip": count(Status::Skip),
        },
        "checks": checks.iter().map(|check| serde_json::json!({
            "name": check.name,
            "status": check.status.as_str(),
            "detail": check.detail,
            "fix": check.fix,
        })).collect::<Vec<_>>(),
    })
}

/// Renders the checks as text, one line per check and an indented `fix:` line when needed.
pub fn to_text(checks: &[Check]) -> String {
    let mut text = String::new();
    for check in checks {
        text.push_str(&format!(
            "[{:4}] {:<22} {}\n",
            check.status.as_str().to_uppercase(),
            check.name,
            check.detail
        ));
        if !check.fix.is_empty() {
            text.push_str(&format!("       {:<22} fix: {}\n", "", check.fix));
        }
    }
    let count = |status: Status| checks.iter().filter(|check| check.status == status).count();
    text.push_str(&format!(
        "{} pass, {} warn, {} fail, {} skip\n",
        count(Status::Pass),
        count(Status::Warn),
        count(Status::Fail),
        count(Status::Skip)
    ));
    text
}

/// `tdcimd doctor [--json] [--config PATH]`: prints the checks and returns the exit code:
/// 0 when nothing failed (warnings allowed), 1 when a check failed, 2 when the output could
/// not be written.
pub fn run(json: bool, config_path: Option<&Path>) -> i32 {
    let checks = checks(config_path);
    let rendered = if json {
        match serde_json::to_string_pretty(&to_json(&checks)) {
            Ok(text) => text + "\n",
            Err(_) => return 2,
        }
    } else {
        to_text(&checks)
    };
    if std::io::stdout()
        .lock()
        .write_all(rendered.as_bytes())
        .is_err()
    {
        return 2;
    }
    if checks.iter().any(|check| check.status == Status::Fail) {
        1
    } else {
        0
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// `ip -details -json link show` on a machine with a 1 Mbit/s controller, a vcan and lo
    /// (iproute2 6.1, abridged).
    const IP_JSON: &str = r#"[
      {"ifindex":1,"ifname":"lo","flags":["LOOPBACK","UP","LOWER_UP"],"mtu":65536,"operstate":"UNKNOWN",
       "link_type":"loopback","address":"00:00:00:00:00:00"},
      {"ifindex":3,"ifname":"can0","flags":["NOARP","UP","LOWER_UP","ECHO"],"mtu":16,"qdisc":"pfifo_fast",
       "operstate":"UP","linkmode":"DEFAULT","group":"default","txqlen":128,"link_type":"can",
       "promiscuity":0,"min_mtu":0,"max_mtu":0,
       "linkinfo":{"info_kind":"can","info_data":{"ctrlmode":[],"state":"ERROR-ACTIVE",
         "berr_counter":{"tx":0,"rx":0},"restart_ms":100,
         "bittiming":{"bitrate":1000000,"sample_point":"0.875","tq":125,"prop_seg":2,
           "phase_seg1":4,"phase_seg2":1,"sjw":1,"brp":1},
         "bittiming_const":{"name":"gs_usb","tseg1":{"min":1,"max":16},"tseg2":{"min":1,"max":8},
           "sjw":{"min":1,"max":4},"brp":{"min":1,"max":1024},"brp_inc":1},
         "clock":8000000}},
       "num_tx_queues":1,"num_rx_queues":1},
      {"ifindex":4,"ifname":"vcan0","flags":["NOARP","UP","LOWER_UP"],"mtu":72,"operstate":"UNKNOWN",
       "link_type":"can","linkinfo":{"info_kind":"vcan"}},
      {"ifindex":5,"ifname":"can1","flags":["NOARP","ECHO"],"mtu":16,"operstate":"DOWN","link_type":"can",
       "linkinfo":{"info_kind":"can","info_data":{"ctrlmode":[],"state":"STOPPED","restart_ms":0}}}
    ]"#;

    fn can_settings() -> Settings {
        Settings {
            backend: "can".into(),
            ..Settings::default()
        }
    }

    fn find<'a>(checks: &'a [Check], name: &str) -> &'a Check {
        checks.iter().find(|check| check.name == name).unwrap()
    }

    #[test]
    fn cpu_lists() {
        assert_eq!(parse_cpu_list("0-2,5,7-8"), Some(vec![0, 1, 2, 5, 7, 8]));
        assert_eq!(parse_cpu_list("3\n"), Some(vec![3]));
        assert_eq!(parse_cpu_list(""), Some(vec![]));
        assert_eq!(parse_cpu_list("2-3,3"), Some(vec![2, 3]));
        assert_eq!(parse_cpu_list("4-2"), None);
        assert_eq!(parse_cpu_list("x"), None);
        assert_eq!(parse_cpu_list("0-7:2/4"), Some((0..=7).collect()));
    }

    #[test]
    fn cmdline_isolation() {
        let line = "BOOT_IMAGE=/vmlinuz-6.1.0-29-rt-amd64 root=UUID=ab12 ro quiet \
                    isolcpus=managed_irq,domain,2-3 nohz_full=2-3 rcu_nocbs=2,3 irqaffinity=0-1 preempt=full";
        let isolation = parse_cmdline(line);
        assert_eq!(isolation.isolcpus, vec![2, 3]);
        assert_eq!(isolation.isolcpus_flags, vec!["managed_irq", "domain"]);
        assert_eq!(isolation.nohz_full, vec![2, 3]);
        assert_eq!(isolation.rcu_nocbs, vec![2, 3]);
        assert_eq!(isolation.irqaffinity, Some(vec![0, 1]));
        assert_eq!(isolation.preempt.as_deref(), Some("full"));

        assert_eq!(parse_cmdline("isolcpus=5").isolcpus, vec![5]);
        assert!(parse_cmdline("isolcpus=5").isolcpus_flags.is_empty());
        assert_eq!(
            parse_cmdline("console=ttyS0 quiet panic=-1"),
            CmdlineIsolation::default()
        );
        // A flag-only value (malformed) gives no CPUs rather than a panic.
        assert!(parse_cmdline("isolcpus=domain").isolcpus.is_empty());
    }

    #[test]
    fn ip_json_links() {
        let links = parse_ip_links(IP_JSON).unwrap();
        let names: Vec<&str> = links.iter().map(|link| link.name.as_str()).collect();
        assert_eq!(names, ["can0", "vcan0", "can1"]);
        let can0 = &links[0];
        assert_eq!(can0.kind, "can");
        assert_eq!(can0.operstate, "up");
        assert_eq!(can0.can_state.as_deref(), Some("ERROR-ACTIVE"));
        assert_eq!(can0.bitrate_bit_s, Some(1_000_000));
        assert_eq!(can0.restart_ms, Some(100));
        assert_eq!(links[1].kind, "vcan");
        assert_eq!(links[1].bitrate_bit_s, None);
        assert_eq!(links[2].operstate, "down");
        assert!(parse_ip_links("not json").is_err());
        assert!(parse_ip_links("{}").is_err());
    }

    #[test]
    fn can_verdicts() {
        let links = parse_ip_links(IP_JSON).unwrap();
        let settings = can_settings();
        assert_eq!(
            evaluate_can_link(&links[0], &settings, true).status,
            Status::Pass
        );
        assert_eq!(
            evaluate_can_link(&links[1], &settings, true).status,
            Status::Pass
        );
        let down = evaluate_can_link(&links[2], &settings, true);
        assert_eq!(down.status, Status::Fail);
        assert!(
            down.fix
                .contains("ip link set can1 up type can bitrate 1000000 restart-ms 100"),
            "{}",
            down.fix
        );
        // Without the CAN backend the same problem is a warning.
        assert_eq!(
            evaluate_can_link(&links[2], &settings, false).status,
            Status::Warn
        );

        let mut slow = links[0].clone();
        slow.bitrate_bit_s = Some(500_000);
        let check = evaluate_can_link(&slow, &settings, true);
        assert_eq!(check.status, Status::Fail);
        assert!(check.detail.contains("500000"), "{}", check.detail);

        let mut no_restart = links[0].clone();
        no_restart.restart_ms = Some(0);
        let check = evaluate_can_link(&no_restart, &settings, true);
        assert_eq!(check.status, Status::Warn);
        assert!(check.fix.contains("restart-ms 100"));

        let mut bus_off = links[0].clone();
        bus_off.can_state = Some("BUS-OFF".into());
        assert_eq!(
            evaluate_can_link(&bus_off, &settings, true).status,
            Status::Fail
        );
    }

    #[test]
    fn can_interface_selection() {
        let machine = Machine {
            ip_json: Some(IP_JSON.into()),
            ..Machine::default()
        };
        let checks = check_can(&machine, &can_settings());
        assert_eq!(checks.len(), 1);
        assert_eq!(checks[0].status, Status::Pass);
        let missing = Settings {
            can_interface: "can7".into(),
            ..can_settings()
        };
        assert_eq!(check_can(&machine, &missing)[0].status, Status::Fail);
        // Not the CAN backend: every CAN interface is reported, problems as warnings.
        let all = check_can(&machine, &Settings::default());
        assert_eq!(all.len(), 3);
        assert_eq!(all[2].status, Status::Warn);
        // No CAN at all.
        assert_eq!(
            check_can(&Machine::default(), &Settings::default())[0].status,
            Status::Skip
        );
        assert_eq!(
            check_can(&Machine::default(), &can_settings())[0].status,
            Status::Fail
        );
        // /sys only (no ip JSON): up, but the bit rate is unknown.
        let sys_only = Machine {
            sys_can_links: vec![("can0".into(), "up".into())],
            ..Machine::default()
        };
        assert_eq!(
            check_can(&sys_only, &can_settings())[0].status,
            Status::Warn
        );
    }

    #[test]
    fn systemctl_show_and_unit_checks() {
        let show = "LoadState=loaded\nActiveState=active\nSubState=running\nUnitFileState=enabled\n\
                    Type=notify\nUser=tdcim\nGroup=tdcim\nLimitRTPRIO=90\nLimitMEMLOCK=infinity\n\
                    AmbientCapabilities=cap_ipc_lock cap_sys_nice\nRemoveIPC=no\nWatchdogUSec=2s\n\
                    Restart=on-failure\nNRestarts=0\n";
        let props = parse_systemctl_show(show);
        assert_eq!(props["AmbientCapabilities"], "cap_ipc_lock cap_sys_nice");
        let machine = Machine {
            systemd_running: true,
            unit_show: Some(show.into()),
            ..Machine::default()
        };
        let checks = check_unit(&machine, &Settings::default());
        assert!(
            checks.iter().all(|check| check.status == Status::Pass),
            "{checks:#?}"
        );

        let bad = show
            .replace("LimitRTPRIO=90", "LimitRTPRIO=0")
            .replace("RemoveIPC=no", "RemoveIPC=yes");
        let machine = Machine {
            systemd_running: true,
            unit_show: Some(bad),
            ..Machine::default()
        };
        let checks = check_unit(&machine, &Settings::default());
        assert_eq!(find(&checks, "unit.limit_rtprio").status, Status::Fail);
        assert!(
            find(&checks, "unit.limit_rtprio")
                .fix
                .contains("LimitRTPRIO=90")
        );
        assert_eq!(find(&checks, "unit.remove_ipc").status, Status::Fail);

        let machine = Machine {
            systemd_running: true,
            unit_show: Some("LoadState=not-found\n".into()),
            ..Machine::default()
        };
        assert_eq!(
            check_unit(&machine, &Settings::default())[0].status,
            Status::Warn
        );
        assert_eq!(
            check_unit(&Machine::default(), &Settings::default())[0].status,
            Status::Skip
        );
    }

    #[test]
    fn kernel_and_limits() {
        let rt = Machine {
            realtime_flag: Some("1".into()),
            kernel_version: Some("#1 SMP PREEMPT_RT Debian 6.1.119-1 (2024-11-22)".into()),
            ..Machine::default()
        };
        assert_eq!(check_kernel(&rt, Status::Fail).status, Status::Pass);
        let stock = Machine {
            kernel_version: Some("#1 SMP PREEMPT_DYNAMIC Debian 6.1.119-1".into()),
            ..Machine::default()
        };
        assert_eq!(check_kernel(&stock, Status::Warn).status, Status::Warn);
        assert_eq!(check_kernel(&stock, Status::Fail).status, Status::Fail);

        let settings = Settings::default();
        let limited = Machine {
            rtprio: Some((0, 0)),
            memlock: Some((8 << 20, 8 << 20)),
            cap_eff: Some(0),
            ..Machine::default()
        };
        assert_eq!(check_rtprio(&limited, &settings).status, Status::Fail);
        assert_eq!(check_memlock(&limited, &settings).status, Status::Fail);
        let unit_like = Machine {
            rtprio: Some((90, 90)),
            memlock: Some((u64::MAX, u64::MAX)),
            ..limited.clone()
        };
        assert_eq!(check_rtprio(&unit_like, &settings).status, Status::Pass);
        assert_eq!(check_memlock(&unit_like, &settings).status, Status::Pass);
        let capable = Machine {
            cap_eff: Some(1 << CAP_SYS_NICE_BIT | 1 << CAP_IPC_LOCK_BIT),
            ..limited
        };
        assert_eq!(check_rtprio(&capable, &settings).status, Status::Pass);
        assert_eq!(check_memlock(&capable, &settings).status, Status::Pass);
        assert_eq!(
            parse_cap_eff("Name:\tx\nCapEff:\t0000000000804000\n"),
            Some(0x80_4000)
        );
    }

    #[test]
    fn isolation_and_governor() {
        let settings = Settings {
            cpu: Some(3),
            ..Settings::default()
        };
        let isolated = Machine {
            n_cpus: 4,
            cmdline: Some("isolcpus=managed_irq,domain,3 nohz_full=3 rcu_nocbs=3".into()),
            isolated: Some("3".into()),
            ..Machine::default()
        };
        assert_eq!(
            check_isolation(&isolated, &settings, Status::Warn).status,
            Status::Pass
        );
        let unpinned = check_isolation(&isolated, &Settings::default(), Status::Warn);
        assert_eq!(unpinned.status, Status::Warn);
        assert!(unpinned.fix.contains("rt.cpu = 3"));
        let plain = Machine {
            n_cpus: 4,
            cmdline: Some("ro quiet".into()),
            ..Machine::default()
        };
        let check = check_isolation(&plain, &settings, Status::Fail);
        assert_eq!(check.status, Status::Fail);
        assert!(
            check
                .fix
                .contains("isolcpus=managed_irq,domain,3 nohz_full=3"),
            "{}",
            check.fix
        );
        let no_nohz = Machine {
            cmdline: Some("isolcpus=3".into()),
            ..isolated
        };
        assert_eq!(
            check_isolation(&no_nohz, &settings, Status::Fail).status,
            Status::Warn
        );

        let governors = Machine {
            governors: vec![(0, "performance".into()), (1, "powersave".into())],
            ..Machine::default()
        };
        let check = check_governor(&governors, Status::Warn);
        assert_eq!(check.status, Status::Warn);
        assert!(check.detail.contains("cpu1=powersave"));
        assert_eq!(
            check_governor(&Machine::default(), Status::Warn).status,
            Status::Pass
        );
    }

    #[test]
    fn dma_latency_access() {
        let settings = Settings::default();
        let denied = |group: &str, mode| Machine {
            dma_latency: Some(DeviceAccess::Denied {
                owner: "root".into(),
                group: group.into(),
                mode,
            }),
            ..Machine::default()
        };
        assert_eq!(
            check_dma_latency(&denied("root", 0o600), &settings, Status::Fail).status,
            Status::Fail
        );
        assert_eq!(
            check_dma_latency(&denied("tdcim", 0o660), &settings, Status::Fail).status,
            Status::Warn
        );
        let writable = Machine {
            dma_latency: Some(DeviceAccess::Writable),
            ..Machine::default()
        };
        assert_eq!(
            check_dma_latency(&writable, &settings, Status::Fail).status,
            Status::Pass
        );
    }

    #[test]
    fn settings_from_config_text() {
        let text = "[rt]\npriority = 70\ncpu = 3\nrequire_rt = true\n[backend]\nkind = \"can\"\ninterface = \"can1\"\n\
                    [[joints]]\nname = \"a\"\nmbar = 0.1\n";
        let settings = Settings::from_toml(None, text);
        assert_eq!(settings.priority, 70);
        assert_eq!(settings.cpu, Some(3));
        assert!(settings.require_rt);
        assert_eq!(settings.backend, "can");
        assert_eq!(settings.can_interface, "can1");
        assert!(settings.error.is_none());
        assert!(Settings::from_toml(None, "[rt\n").error.is_some());
        let example = include_str!("../../systemd/tdcimd.toml.example");
        let settings = Settings::from_toml(None, example);
        assert!(settings.error.is_none(), "{:?}", settings.error);
        assert_eq!(settings.priority, 80);
    }

    #[test]
    fn report_formats() {
        let checks = evaluate(&Machine::default(), &Settings::default());
        assert!(checks.iter().any(|check| check.status == Status::Fail));
        let json = to_json(&checks);
        assert_eq!(json["ok"], false);
        assert_eq!(json["checks"].as_array().unwrap().len(), checks.len());
        let text = to_text(&checks);
        assert!(text.contains("[FAIL]"), "{text}");
        assert!(text.contains("fix:"), "{text}");
        // Every non-pass, non-skip verdict says what to change.
        for check in &checks {
            if matches!(check.status, Status::Warn | Status::Fail) {
                assert!(!check.fix.is_empty(), "{check:?}");
            }
        }
    }
}
