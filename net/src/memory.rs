//! The memory a process may plan to use: [`MemoryLimit`], read once by
//! every process that sizes a run (the agent, the auctioneer, `scenario`'s
//! budget), so that a run too big for the machine is refused before it
//! starts rather than aborting hours later.
//!
//! The limit is `AUCMDP_MEMORY_LIMIT` ([`MEMORY_LIMIT_VAR`]) when it is set,
//! and otherwise the smallest of those the kernel would hold this process
//! to: `MemAvailable` of /proc/meminfo (what the machine has available), the
//! soft `RLIMIT_AS` and `RLIMIT_DATA` less what the process already maps
//! (`VmSize`, `VmData`), and the memory cgroup's limit, of the process's own
//! cgroup and of each ancestor, less what that cgroup has in use. Each of
//! them alone stops the run when it is exceeded (the machine runs out, an
//! allocation past an rlimit is refused, the cgroup reclaims and then kills),
//! so the run must fit under all of them, and the smallest is the one that
//! binds; its source names it in the refusal ([`MemoryLimit::check`]).
//!
//! The reading is pure: [`MemoryLimit::from_files`] takes the files as a
//! function gives them, and a file not as the kernel writes it is an error
//! naming the file and the line, never ignored: a limit misread would let a
//! run start that aborts hours later. [`parse_bytes`] and [`human`] read and
//! print the sizes.

use crate::{one_line, FlagError};
use std::path::{Path, PathBuf};

/// The memory a process may plan to use, and where the figure comes from.
///
/// [`MemoryLimit::of_this_machine`] reads it. `AUCMDP_MEMORY_LIMIT` (bytes,
/// or with a `K`, `M`, `G` or `T` suffix, powers of 1024), when set,
/// replaces every measured limit: it plans for another machine, or says
/// what the measurements cannot know. Otherwise the limit is the smallest
/// of those the kernel would hold this process to:
///
/// - `MemAvailable` of /proc/meminfo: what the machine has available.
/// - The soft `RLIMIT_AS` (`ulimit -v`) less the address space the process
///   already maps (`VmSize` of /proc/self/status): the limit counts every
///   mapping, the executable, the libraries and the thread stacks too, so
///   only the rest is left for what the run allocates.
/// - The soft `RLIMIT_DATA` (`ulimit -d`) less the data the process already
///   maps (`VmData`): since Linux 4.7 the limit counts every private
///   writable mapping (the heap and malloc's anonymous maps, not the
///   stack), and the kernel holds the total, `VmData`, to it, so the same
///   subtraction applies.
/// - The memory cgroup's limit, of the process's own cgroup and of each of
///   its ancestors up to the hierarchy's mount whose files can be read,
///   each less what that cgroup has in use (an ancestor's use counts its
///   other children too): v2 `memory.max` (`max`: none) less
///   `memory.current`; v1 `memory.limit_in_bytes` (2^62 and over, such as
///   9223372036854771712: none) less `memory.usage_in_bytes`, the walk up
///   stopping at an ancestor whose `memory.use_hierarchy` is 0 (it charges
///   nothing of its children). The use leaves out the inactive page cache
///   (`inactive_file`, v1 `total_inactive_file`, of `memory.stat`), which
///   the kernel reclaims before it refuses memory, as `MemAvailable` does
///   (and the kubelet's working set): a cgroup that its page cache filled
///   is not full.
///
/// The rlimits come from /proc/self/limits, the kernel's rendering of the
/// values `getrlimit` returns (`unlimited` is `RLIM_INFINITY`): the
/// workspace forbids `unsafe`, and so the call itself. The cgroups are found
/// through /proc/self/cgroup and /proc/self/mountinfo (which hierarchy is
/// mounted where, and from which root: a container's /sys/fs/cgroup is its
/// own cgroup), under /sys/fs/cgroup by the usual layout when mountinfo
/// cannot be read.
///
/// A file that is missing or cannot be read gives no limit: no /proc, no
/// memory controller, an ancestor outside a container. A file that is there
/// but not as the kernel writes it is an error naming the file and the line
/// (and `AUCMDP_MEMORY_LIMIT`, which replaces the reading), never ignored: a
/// limit misread would let a run start that aborts hours later.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MemoryLimit {
    pub bytes: u64,
    /// Where the figure comes from, for the error message: "more than the
    /// 3.7 GiB of {source}".
    pub source: String,
}

/// The environment variable that overrides the memory limit.
pub const MEMORY_LIMIT_VAR: &str = "AUCMDP_MEMORY_LIMIT";

/// Parses `64G`, `512M`, `1048576`.
pub fn parse_bytes(text: &str) -> Option<u64> {
    let t = text.trim();
    let (digits, shift) = match t.char_indices().last()? {
        (i, 'K' | 'k') => (&t[..i], 10),
        (i, 'M' | 'm') => (&t[..i], 20),
        (i, 'G' | 'g') => (&t[..i], 30),
        (i, 'T' | 't') => (&t[..i], 40),
        _ => (t, 0),
    };
    digits.parse::<u64>().ok()?.checked_mul(1u64 << shift)
}

/// A cgroup v1 memory limit at or over this is none: the kernel's
/// "unlimited" is `LONG_MAX` rounded down to a page, 9223372036854771712
/// with 4 KiB pages.
const CGROUP_V1_UNLIMITED: u64 = 1 << 62;

/// Which cgroup hierarchy a [`MemoryCgroup`] is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CgroupVersion {
    V1,
    V2,
}

impl CgroupVersion {
    /// The limit's file, the use's file and the inactive page cache's key
    /// in `memory.stat`.
    fn files(self) -> (&'static str, &'static str, &'static str) {
        match self {
            CgroupVersion::V2 => ("memory.max", "memory.current", "inactive_file"),
            CgroupVersion::V1 => (
                "memory.limit_in_bytes",
                "memory.usage_in_bytes",
                "total_inactive_file",
            ),
        }
    }
}

/// The process's cgroup in one hierarchy that can hold a memory limit: its
/// directory, and the hierarchy's mount, the last ancestor that can be seen.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MemoryCgroup {
    pub version: CgroupVersion,
    pub dir: PathBuf,
    pub mount: PathBuf,
}

const MEMINFO: &str = "/proc/meminfo";
const LIMITS: &str = "/proc/self/limits";
const STATUS: &str = "/proc/self/status";
const PROC_CGROUP: &str = "/proc/self/cgroup";
const MOUNTINFO: &str = "/proc/self/mountinfo";

/// A file not as the kernel writes it: the error names it and the line.
fn unreadable(file: &Path, line: &str, why: &str) -> FlagError {
    FlagError::of(
        file.display().to_string(),
        format!(
            "cannot read this process's memory limit from `{}`: {why}; set {MEMORY_LIMIT_VAR} (such as {MEMORY_LIMIT_VAR}=16G) to give the limit instead",
            one_line(line)
        ),
    )
}

/// A `Key:   123 kB` line of /proc/meminfo or /proc/self/status, in bytes;
/// `None` without the line.
fn kib_field(file: &Path, text: &str, key: &str) -> Result<Option<u64>, FlagError> {
    let Some(line) = text.lines().find(|l| l.split(':').next() == Some(key)) else {
        return Ok(None);
    };
    let mut words = line[key.len() + 1..].split_whitespace();
    match (
        words.next().map(str::parse::<u64>),
        words.next(),
        words.next(),
    ) {
        (Some(Ok(kib)), Some("kB") | None, None) => kib
            .checked_mul(1024)
            .map(Some)
            .ok_or_else(|| unreadable(file, line, "the size overflows")),
        _ => Err(unreadable(file, line, "expected a number of kB")),
    }
}

/// The soft limit of the line of /proc/self/limits named `name` (such as
/// `Max address space`); `None` if it is `unlimited` or missing.
fn soft_rlimit(file: &Path, text: &str, name: &str) -> Result<Option<u64>, FlagError> {
    let Some(line) = text.lines().find(|l| l.starts_with(name)) else {
        return Ok(None);
    };
    match line[name.len()..].split_whitespace().next() {
        Some("unlimited") => Ok(None),
        Some(soft) => soft.parse::<u64>().map(Some).map_err(|_| {
            unreadable(
                file,
                line,
                &format!("the soft limit \"{soft}\" is not a number of bytes or `unlimited`"),
            )
        }),
        None => Err(unreadable(file, line, "no soft limit")),
    }
}

/// One rlimit as a limit: its soft value less what the process has mapped
/// that it counts (`vm_key` of /proc/self/status).
fn rlimit_limit(
    limits: &str,
    status: Option<&str>,
    (name, resource, what, vm_key): (&str, &str, &str, &str),
) -> Result<Option<MemoryLimit>, FlagError> {
    let Some(limit) = soft_rlimit(Path::new(LIMITS), limits, name)? else {
        return Ok(None);
    };
    let mapped = match status {
        Some(status) => kib_field(Path::new(STATUS), status, vm_key)?.unwrap_or(0),
        None => 0,
    };
    Ok(Some(MemoryLimit {
        bytes: limit.saturating_sub(mapped),
        source: format!(
            "the process's {what} ({resource}: {} less the {} already mapped, {vm_key})",
            human(limit),
            human(mapped)
        ),
    }))
}

/// `\040` and the other octal escapes of a mountinfo path.
fn unescape_mount_path(path: &str) -> String {
    let bytes = path.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let escaped = bytes.get(i + 1..i + 4).and_then(|digits| {
            let digits = std::str::from_utf8(digits).ok()?;
            u8::from_str_radix(digits, 8).ok()
        });
        match (bytes[i], escaped) {
            (b'\\', Some(byte)) => {
                out.push(byte);
                i += 4;
            }
            (byte, _) => {
                out.push(byte);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The process's memory cgroups from the texts of /proc/self/cgroup and
/// /proc/self/mountinfo (`None`: unreadable, and the usual layout assumed:
/// v2 at /sys/fs/cgroup, v1's memory at /sys/fs/cgroup/memory, both from
/// the root). A v2 cgroup is listed whether or not its memory controller is
/// on (its `memory.max` tells); a hierarchy that is not mounted, or whose
/// mount does not reach the process's cgroup, gives nothing. A line of
/// either file not in the kernel's format is an error naming it.
pub fn memory_cgroups(
    proc_cgroup: &str,
    mountinfo: Option<&str>,
) -> Result<Vec<MemoryCgroup>, FlagError> {
    // (version, mount root, mount point), in mountinfo's order.
    let mut mounts: Vec<(CgroupVersion, String, PathBuf)> = Vec::new();
    match mountinfo {
        Some(text) => {
            for line in text.lines().filter(|l| !l.trim().is_empty()) {
                let bad = || unreadable(Path::new(MOUNTINFO), line, "not a mountinfo line");
                let (before, after) = line.split_once(" - ").ok_or_else(bad)?;
                let before: Vec<&str> = before.split_whitespace().collect();
                let after: Vec<&str> = after.split_whitespace().collect();
                let (Some(root), Some(point), Some(&fstype)) =
                    (before.get(3), before.get(4), after.first())
                else {
                    return Err(bad());
                };
                let options = after.get(2).copied().unwrap_or("");
                let version = match fstype {
                    "cgroup2" => CgroupVersion::V2,
                    "cgroup" if options.split(',').any(|o| o == "memory") => CgroupVersion::V1,
                    _ => continue,
                };
                mounts.push((
                    version,
                    unescape_mount_path(root),
                    PathBuf::from(unescape_mount_path(point)),
                ));
            }
        }
        None => {
            mounts.push((
                CgroupVersion::V2,
                "/".to_string(),
                PathBuf::from("/sys/fs/cgroup"),
            ));
            mounts.push((
                CgroupVersion::V1,
                "/".to_string(),
                PathBuf::from("/sys/fs/cgroup/memory"),
            ));
        }
    }
    let mut cgroups = Vec::new();
    for line in proc_cgroup.lines().filter(|l| !l.trim().is_empty()) {
        let mut fields = line.splitn(3, ':');
        let (Some(id), Some(controllers), Some(path)) =
            (fields.next(), fields.next(), fields.next())
        else {
            return Err(unreadable(
                Path::new(PROC_CGROUP),
                line,
                "expected `ID:CONTROLLERS:PATH`",
            ));
        };
        let version = if id == "0" && controllers.is_empty() {
            CgroupVersion::V2
        } else if controllers.split(',').any(|c| c == "memory") {
            CgroupVersion::V1
        } else {
            continue;
        };
        let found = mounts.iter().find_map(|(v, root, point)| {
            let rel = Path::new(path).strip_prefix(root).ok()?;
            // A cgroup outside the namespace's root (`/../x`) cannot be seen.
            let inside = rel
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
            (*v == version && inside).then(|| MemoryCgroup {
                version,
                dir: point.join(rel),
                mount: point.clone(),
            })
        });
        cgroups.extend(found);
    }
    Ok(cgroups)
}

/// A number of bytes in a cgroup file (`file`, `text`).
fn cgroup_bytes(file: &Path, text: &str, what: &str) -> Result<u64, FlagError> {
    let t = text.trim();
    t.parse::<u64>()
        .map_err(|_| unreadable(file, t, &format!("expected a number of bytes{what}")))
}

/// The value of `key` in a `memory.stat` text; `None` without the line.
fn stat_field(file: &Path, text: &str, key: &str) -> Result<Option<u64>, FlagError> {
    let Some(line) = text
        .lines()
        .find(|l| l.split_whitespace().next() == Some(key))
    else {
        return Ok(None);
    };
    match line.split_whitespace().nth(1).map(str::parse::<u64>) {
        Some(Ok(v)) => Ok(Some(v)),
        _ => Err(unreadable(file, line, "expected `KEY BYTES`")),
    }
}

/// The limits of one cgroup and of its ancestors up to its hierarchy's
/// mount, each less its use, as `read` gives their files.
fn cgroup_limits(
    cgroup: &MemoryCgroup,
    read: &dyn Fn(&Path) -> Option<String>,
) -> Result<Vec<MemoryLimit>, FlagError> {
    let (limit_file, use_file, inactive_key) = cgroup.version.files();
    let mut limits = Vec::new();
    let mut dir = cgroup.dir.as_path();
    loop {
        let file = dir.join(limit_file);
        // No file: no memory controller here (a v2 root, a controller not
        // enabled), or a directory this process cannot read.
        if let Some(text) = read(&file) {
            let limit = match (cgroup.version, text.trim()) {
                (CgroupVersion::V2, "max") => None,
                (CgroupVersion::V2, _) => Some(cgroup_bytes(&file, &text, " or `max`")?),
                (CgroupVersion::V1, _) => Some(cgroup_bytes(&file, &text, "")?)
                    .filter(|&bytes| bytes < CGROUP_V1_UNLIMITED),
            };
            if let Some(limit) = limit {
                let used_file = dir.join(use_file);
                let used = match read(&used_file) {
                    Some(text) => cgroup_bytes(&used_file, &text, "")?,
                    None => 0,
                };
                let stat_file = dir.join("memory.stat");
                let inactive = match read(&stat_file) {
                    Some(text) => stat_field(&stat_file, &text, inactive_key)?.unwrap_or(0),
                    None => 0,
                };
                let in_use = used.saturating_sub(inactive);
                limits.push(MemoryLimit {
                    bytes: limit.saturating_sub(in_use),
                    source: format!(
                        "the cgroup's {limit_file} ({}: {} less the {} in use)",
                        file.display(),
                        human(limit),
                        human(in_use)
                    ),
                });
            }
        }
        if dir == cgroup.mount {
            break;
        }
        let Some(parent) = dir.parent() else { break };
        // v1: a parent without use_hierarchy charges nothing of its
        // children, nor does any cgroup above it.
        if cgroup.version == CgroupVersion::V1
            && read(&parent.join("memory.use_hierarchy")).is_some_and(|t| t.trim() == "0")
        {
            break;
        }
        dir = parent;
    }
    Ok(limits)
}

impl MemoryLimit {
    /// This process's limit (see [`MemoryLimit`]); a bad
    /// `AUCMDP_MEMORY_LIMIT`, or a limit file not as the kernel writes it,
    /// is an error naming it and its value.
    pub fn of_this_machine() -> Result<MemoryLimit, FlagError> {
        let env = std::env::var(MEMORY_LIMIT_VAR).ok();
        MemoryLimit::from_files(env.as_deref(), &|path| std::fs::read_to_string(path).ok())
    }

    /// The limit from `AUCMDP_MEMORY_LIMIT`'s value (`env`) and the files
    /// as `read` gives them (`None`: missing or unreadable): what
    /// [`MemoryLimit::of_this_machine`] reads, for tests without the
    /// machine.
    pub fn from_files(
        env: Option<&str>,
        read: &dyn Fn(&Path) -> Option<String>,
    ) -> Result<MemoryLimit, FlagError> {
        if let Some(value) = env {
            return parse_bytes(value)
                .map(|bytes| MemoryLimit {
                    bytes,
                    source: format!("{MEMORY_LIMIT_VAR}={value}"),
                })
                .ok_or_else(|| {
                    FlagError::of(
                        MEMORY_LIMIT_VAR.to_string(),
                        format!("\"{value}\" is not a size such as 64G, 512M or 1048576"),
                    )
                });
        }
        // The first of the smallest: MemAvailable before an equal limit.
        Ok(MemoryLimit::measured(read)?
            .into_iter()
            .min_by_key(|l| l.bytes)
            .unwrap_or_else(|| MemoryLimit {
                bytes: u64::MAX,
                source: "no limit found (no MemAvailable, rlimit or cgroup limit)".to_string(),
            }))
    }

    /// Every limit the files give, `AUCMDP_MEMORY_LIMIT` aside: the
    /// machine's `MemAvailable`, `RLIMIT_AS`, `RLIMIT_DATA`, then each
    /// cgroup's from the process's own up.
    pub fn measured(read: &dyn Fn(&Path) -> Option<String>) -> Result<Vec<MemoryLimit>, FlagError> {
        let mut limits = Vec::new();
        if let Some(meminfo) = read(Path::new(MEMINFO)) {
            if let Some(bytes) = kib_field(Path::new(MEMINFO), &meminfo, "MemAvailable")? {
                limits.push(MemoryLimit {
                    bytes,
                    source: "this machine's available memory (MemAvailable)".to_string(),
                });
            }
        }
        if let Some(rlimits) = read(Path::new(LIMITS)) {
            let status = read(Path::new(STATUS));
            for rlimit in [
                (
                    "Max address space",
                    "RLIMIT_AS",
                    "address-space limit",
                    "VmSize",
                ),
                ("Max data size", "RLIMIT_DATA", "data limit", "VmData"),
            ] {
                limits.extend(rlimit_limit(&rlimits, status.as_deref(), rlimit)?);
            }
        }
        if let Some(proc_cgroup) = read(Path::new(PROC_CGROUP)) {
            let mountinfo = read(Path::new(MOUNTINFO));
            for cgroup in memory_cgroups(&proc_cgroup, mountinfo.as_deref())? {
                limits.extend(cgroup_limits(&cgroup, read)?);
            }
        }
        Ok(limits)
    }

    /// Refuses `need` bytes beyond the limit: `what` names the input and its
    /// fields, `detail` how the estimate is made. The one refusal message.
    pub fn check(&self, what: &str, need: u64, detail: &str) -> Result<(), FlagError> {
        if need <= self.bytes {
            return Ok(());
        }
        Err(FlagError::of(
            what.to_string(),
            format!(
                "needs about {} of memory ({detail}), more than the {} of {}; to run it, give it more memory (a bigger machine, a higher limit); to plan for another machine, set {MEMORY_LIMIT_VAR} (such as {MEMORY_LIMIT_VAR}=256G), which replaces the measured limits",
                human(need),
                human(self.bytes),
                self.source
            ),
        ))
    }
}

/// `1.5 GiB`, `12.0 MiB`, `900 B`.
pub fn human(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["KiB", "MiB", "GiB", "TiB", "PiB"];
    if bytes < 1024 {
        return format!("{bytes} B");
    }
    let mut v = bytes as f64 / 1024.0;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    format!("{v:.1} {}", UNITS[unit])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_and_print() {
        assert_eq!(parse_bytes("64G"), Some(64 << 30));
        assert_eq!(parse_bytes("512m"), Some(512 << 20));
        assert_eq!(parse_bytes("1048576"), Some(1 << 20));
        assert_eq!(parse_bytes("x"), None);
        assert_eq!(parse_bytes("99999999999T"), None);
        assert_eq!(human(1536), "1.5 KiB");
        assert_eq!(human(3 << 30), "3.0 GiB");
        let limit = MemoryLimit {
            bytes: 1 << 30,
            source: "a test".to_string(),
        };
        assert!(limit.check("f", 1 << 29, "d").is_ok());
        let msg = limit
            .check("f: field `patients` = 3000", 2 << 30, "3000 policies")
            .expect_err("over")
            .to_string();
        assert!(
            msg.starts_with("f: field `patients` = 3000: needs about 2.0 GiB"),
            "{msg}"
        );
        assert!(
            msg.contains("1.0 GiB of a test") && msg.contains(MEMORY_LIMIT_VAR),
            "{msg}"
        );
    }

    /// A fake machine: the files `read` finds, and nothing else.
    fn machine<'a>(files: &'a [(&'a str, String)]) -> impl Fn(&Path) -> Option<String> + 'a {
        move |path| {
            files
                .iter()
                .find(|(p, _)| Path::new(p) == path)
                .map(|(_, text)| text.clone())
        }
    }

    const G: u64 = 1 << 30;
    const M: u64 = 1 << 20;

    fn meminfo() -> (&'static str, String) {
        (
            MEMINFO,
            "MemTotal:       24000000 kB\nMemFree:  1000 kB\nMemAvailable:   16777216 kB\n"
                .to_string(),
        )
    }

    /// /proc/self/limits with these soft limits of the address space and
    /// the data (`None`: unlimited).
    fn limits(address: Option<u64>, data: Option<u64>) -> (&'static str, String) {
        let show = |v: Option<u64>| v.map_or("unlimited".to_string(), |v| v.to_string());
        (
            LIMITS,
            format!(
                "Limit                     Soft Limit           Hard Limit           Units     \n\
                 Max cpu time              unlimited            unlimited            seconds   \n\
                 Max data size             {:<20} unlimited            bytes     \n\
                 Max stack size            8388608              unlimited            bytes     \n\
                 Max address space         {:<20} unlimited            bytes     \n\
                 Max nice priority         0                    0                    \n",
                show(data),
                show(address)
            ),
        )
    }

    /// 100 MiB mapped, 50 MiB of it data.
    fn status() -> (&'static str, String) {
        (
            STATUS,
            "Name:\tscenario\nVmPeak:\t  110000 kB\nVmSize:\t  102400 kB\nVmData:\t   51200 kB\n"
                .to_string(),
        )
    }

    fn file(path: &'static str, text: &str) -> (&'static str, String) {
        (path, text.to_string())
    }

    const V2_MOUNT: &str = "25 1 0:26 / /sys/fs/cgroup rw,nosuid,nodev,noexec,relatime shared:4 - cgroup2 cgroup2 rw,nsdelegate,memory_recursiveprot\n";
    /// This machine's: v1 controllers, memory among them, and an unified
    /// v2 hierarchy without the memory controller.
    const HYBRID_MOUNTS: &str =
        "32 23 0:29 / /sys/fs/cgroup rw,relatime - tmpfs tmpfs rw,mode=755\n\
        33 32 0:30 / /sys/fs/cgroup/cpu rw,relatime - cgroup cgroup rw,cpu\n\
        36 32 0:33 / /sys/fs/cgroup/memory rw,relatime - cgroup cgroup rw,memory\n\
        42 32 0:39 / /sys/fs/cgroup/unified rw,relatime - cgroup2 cgroup2 rw\n";
    const HYBRID_CGROUP: &str = "9:name=systemd:/\n4:memory:/process_api/x\n1:cpu:/\n0::/\n";
    const V1_NONE: &str = "9223372036854771712\n";

    /// Every reading: the limit that binds and what its source names, or
    /// the error and what it names.
    #[test]
    fn the_limit_is_the_smallest_the_kernel_would_enforce() {
        type Files = Vec<(&'static str, String)>;
        type Want = Result<(u64, &'static [&'static str]), &'static [&'static str]>;
        let v2 = |path: &str| -> Files {
            vec![
                meminfo(),
                (PROC_CGROUP, format!("0::{path}\n")),
                file(MOUNTINFO, V2_MOUNT),
            ]
        };
        let hybrid = || {
            vec![
                meminfo(),
                file(PROC_CGROUP, HYBRID_CGROUP),
                file(MOUNTINFO, HYBRID_MOUNTS),
                file("/sys/fs/cgroup/memory/memory.limit_in_bytes", V1_NONE),
                file(
                    "/sys/fs/cgroup/memory/process_api/memory.limit_in_bytes",
                    V1_NONE,
                ),
                file(
                    "/sys/fs/cgroup/memory/process_api/x/memory.limit_in_bytes",
                    V1_NONE,
                ),
            ]
        };
        let with = |mut base: Files, more: &[(&'static str, &str)]| {
            // Later entries replace earlier ones of the same path.
            for &(path, text) in more {
                base.retain(|(p, _)| *p != path);
                base.push(file(path, text));
            }
            base
        };
        let available: &[&str] = &["this machine's available memory (MemAvailable)"];
        let cases: Vec<(&str, Option<&str>, Files, Want)> = vec![
            ("MemAvailable alone", None, vec![meminfo()], Ok((16 * G, available))),
            (
                "no files at all (no /proc): no limit",
                None,
                vec![],
                Ok((u64::MAX, &["no limit found"])),
            ),
            (
                "no MemAvailable line (a kernel before 3.14): no limit",
                None,
                vec![file(MEMINFO, "MemTotal: 1000 kB\n")],
                Ok((u64::MAX, &["no limit found"])),
            ),
            (
                "RLIMIT_AS binds, less the address space already mapped",
                None,
                vec![meminfo(), limits(Some(4_096_000_000), None), status()],
                Ok((
                    4_096_000_000 - 100 * M,
                    &["the process's address-space limit (RLIMIT_AS: 3.8 GiB less the 100.0 MiB already mapped, VmSize)"],
                )),
            ),
            (
                "RLIMIT_AS without /proc/self/status: the whole limit",
                None,
                vec![meminfo(), limits(Some(4_096_000_000), None)],
                Ok((4_096_000_000, &["RLIMIT_AS: 3.8 GiB less the 0 B already mapped"])),
            ),
            (
                "RLIMIT_AS over MemAvailable: MemAvailable binds",
                None,
                vec![meminfo(), limits(Some(64 * G), None), status()],
                Ok((16 * G, available)),
            ),
            (
                "rlimits unlimited (RLIM_INFINITY)",
                None,
                vec![meminfo(), limits(None, None), status()],
                Ok((16 * G, available)),
            ),
            (
                "RLIMIT_DATA binds, less the data already mapped",
                None,
                vec![meminfo(), limits(Some(8 * G), Some(2 * G)), status()],
                Ok((
                    2 * G - 50 * M,
                    &["the process's data limit (RLIMIT_DATA: 2.0 GiB less the 50.0 MiB already mapped, VmData)"],
                )),
            ),
            (
                "AUCMDP_MEMORY_LIMIT replaces a smaller measured limit",
                Some("32G"),
                vec![meminfo(), limits(Some(G), None), status()],
                Ok((32 * G, &["AUCMDP_MEMORY_LIMIT=32G"])),
            ),
            (
                "AUCMDP_MEMORY_LIMIT replaces a larger one too",
                Some("1M"),
                vec![meminfo()],
                Ok((M, &["AUCMDP_MEMORY_LIMIT=1M"])),
            ),
            (
                "a bad AUCMDP_MEMORY_LIMIT",
                Some("lots"),
                vec![meminfo()],
                Err(&["AUCMDP_MEMORY_LIMIT: \"lots\" is not a size"]),
            ),
            (
                "v2: the own cgroup's memory.max less memory.current, the inactive cache left out",
                None,
                with(
                    v2("/a/b"),
                    &[
                        ("/sys/fs/cgroup/a/b/memory.max", "1073741824\n"),
                        ("/sys/fs/cgroup/a/b/memory.current", "314572800\n"),
                        ("/sys/fs/cgroup/a/b/memory.stat", "anon 1000\nfile 104857600\nactive_file 0\ninactive_file 104857600\n"),
                    ],
                ),
                Ok((
                    G - 200 * M,
                    &["the cgroup's memory.max (/sys/fs/cgroup/a/b/memory.max: 1.0 GiB less the 200.0 MiB in use)"],
                )),
            ),
            (
                "v2: `max` here, an ancestor's limit (its other children's use counted) binds",
                None,
                with(
                    v2("/a/b"),
                    &[
                        ("/sys/fs/cgroup/a/b/memory.max", "max\n"),
                        ("/sys/fs/cgroup/a/b/memory.current", "1000\n"),
                        ("/sys/fs/cgroup/a/memory.max", "2147483648\n"),
                        ("/sys/fs/cgroup/a/memory.current", "1610612736\n"),
                    ],
                ),
                Ok((
                    512 * M,
                    &["the cgroup's memory.max (/sys/fs/cgroup/a/memory.max: 2.0 GiB less the 1.5 GiB in use)"],
                )),
            ),
            (
                "v2 nested: the own cgroup's limit under a larger ancestor's",
                None,
                with(
                    v2("/a/b/c"),
                    &[
                        ("/sys/fs/cgroup/a/b/c/memory.max", "1073741824\n"),
                        ("/sys/fs/cgroup/a/b/c/memory.current", "0\n"),
                        ("/sys/fs/cgroup/a/b/memory.max", "max\n"),
                        ("/sys/fs/cgroup/a/memory.max", "4294967296\n"),
                        ("/sys/fs/cgroup/a/memory.current", "0\n"),
                    ],
                ),
                Ok((G, &["/sys/fs/cgroup/a/b/c/memory.max: 1.0 GiB"])),
            ),
            (
                "v2 without the memory controller (no memory.max): none",
                None,
                v2("/a/b"),
                Ok((16 * G, available)),
            ),
            (
                "v2, an unreadable level (no memory.current) counts its limit whole",
                None,
                with(v2("/a"), &[("/sys/fs/cgroup/a/memory.max", "536870912\n")]),
                Ok((512 * M, &["/sys/fs/cgroup/a/memory.max: 512.0 MiB less the 0 B in use"])),
            ),
            (
                "v2, more in use than the limit: nothing left",
                None,
                with(
                    v2("/a"),
                    &[
                        ("/sys/fs/cgroup/a/memory.max", "1073741824\n"),
                        ("/sys/fs/cgroup/a/memory.current", "2147483648\n"),
                    ],
                ),
                Ok((0, &["/sys/fs/cgroup/a/memory.max"])),
            ),
            (
                "v2 in a container: the mount's root is the container's cgroup",
                None,
                vec![
                    meminfo(),
                    file(PROC_CGROUP, "0::/docker/abc\n"),
                    file(MOUNTINFO, "600 500 0:26 /docker/abc /sys/fs/cgroup ro,nosuid - cgroup2 cgroup rw\n"),
                    file("/sys/fs/cgroup/memory.max", "536870912\n"),
                    file("/sys/fs/cgroup/memory.current", "0\n"),
                    // Not the container's: never read.
                    file("/sys/fs/cgroup/docker/abc/memory.max", "1\n"),
                ],
                Ok((512 * M, &["the cgroup's memory.max (/sys/fs/cgroup/memory.max: 512.0 MiB"])),
            ),
            (
                "v2, a cgroup outside the namespace's root: not seen",
                None,
                with(v2("/../other"), &[("/sys/fs/other/memory.max", "1\n")]),
                Ok((16 * G, available)),
            ),
            (
                "no mountinfo: the usual layout",
                None,
                vec![
                    meminfo(),
                    file(PROC_CGROUP, "0::/a\n"),
                    file("/sys/fs/cgroup/a/memory.max", "1073741824\n"),
                    file("/sys/fs/cgroup/a/memory.current", "0\n"),
                ],
                Ok((G, &["/sys/fs/cgroup/a/memory.max"])),
            ),
            (
                "a mount point with an escaped space",
                None,
                vec![
                    meminfo(),
                    file(PROC_CGROUP, "0::/a\n"),
                    file(MOUNTINFO, "25 1 0:26 / /mnt/cg\\040two rw - cgroup2 cgroup2 rw\n"),
                    file("/mnt/cg two/a/memory.max", "1073741824\n"),
                ],
                Ok((G, &["/mnt/cg two/a/memory.max"])),
            ),
            (
                "v1 (this machine's hybrid layout), unlimited at every level",
                None,
                hybrid(),
                Ok((16 * G, available)),
            ),
            (
                "v1: memory.limit_in_bytes less memory.usage_in_bytes, the subtree's inactive cache left out",
                None,
                with(
                    hybrid(),
                    &[
                        ("/sys/fs/cgroup/memory/process_api/x/memory.limit_in_bytes", "1073741824\n"),
                        ("/sys/fs/cgroup/memory/process_api/x/memory.usage_in_bytes", "157286400\n"),
                        ("/sys/fs/cgroup/memory/process_api/x/memory.stat", "cache 1\ninactive_file 1\ntotal_inactive_file 52428800\n"),
                    ],
                ),
                Ok((
                    G - 100 * M,
                    &["the cgroup's memory.limit_in_bytes (/sys/fs/cgroup/memory/process_api/x/memory.limit_in_bytes: 1.0 GiB less the 100.0 MiB in use)"],
                )),
            ),
            (
                "v1: the parent's limit binds",
                None,
                with(
                    hybrid(),
                    &[
                        ("/sys/fs/cgroup/memory/process_api/memory.limit_in_bytes", "2147483648\n"),
                        ("/sys/fs/cgroup/memory/process_api/memory.usage_in_bytes", "2042626048\n"),
                    ],
                ),
                Ok((100 * M, &["/sys/fs/cgroup/memory/process_api/memory.limit_in_bytes: 2.0 GiB"])),
            ),
            (
                "v1: a parent with use_hierarchy 0 charges nothing of its children, nor any above it",
                None,
                with(
                    hybrid(),
                    &[
                        ("/sys/fs/cgroup/memory/process_api/memory.use_hierarchy", "0\n"),
                        ("/sys/fs/cgroup/memory/process_api/memory.limit_in_bytes", "1048576\n"),
                        ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "1048576\n"),
                    ],
                ),
                Ok((16 * G, available)),
            ),
            (
                "v1, memory mounted with another controller",
                None,
                vec![
                    meminfo(),
                    file(PROC_CGROUP, "3:cpu,memory:/job\n"),
                    file(MOUNTINFO, "40 32 0:33 / /sys/fs/cgroup/cpu,memory rw - cgroup cgroup rw,cpu,memory\n"),
                    file("/sys/fs/cgroup/cpu,memory/job/memory.limit_in_bytes", "1073741824\n"),
                ],
                Ok((G, &["/sys/fs/cgroup/cpu,memory/job/memory.limit_in_bytes"])),
            ),
            (
                "the smallest of all: a cgroup under an rlimit under MemAvailable",
                None,
                with(
                    v2("/a"),
                    &[
                        ("/sys/fs/cgroup/a/memory.max", "1073741824\n"),
                        ("/sys/fs/cgroup/a/memory.current", "0\n"),
                    ],
                )
                .into_iter()
                .chain([limits(Some(2 * G), Some(3 * G)), status()])
                .collect(),
                Ok((G, &["/sys/fs/cgroup/a/memory.max"])),
            ),
            // Garbage: an error naming the file and the line.
            (
                "garbage memory.max",
                None,
                with(v2("/a"), &[("/sys/fs/cgroup/a/memory.max", "lots\n")]),
                Err(&["/sys/fs/cgroup/a/memory.max: cannot read this process's memory limit from `lots`: expected a number of bytes or `max`", "AUCMDP_MEMORY_LIMIT"]),
            ),
            (
                "garbage memory.current",
                None,
                with(
                    v2("/a"),
                    &[
                        ("/sys/fs/cgroup/a/memory.max", "1073741824\n"),
                        ("/sys/fs/cgroup/a/memory.current", "-5\n"),
                    ],
                ),
                Err(&["/sys/fs/cgroup/a/memory.current", "`-5`"]),
            ),
            (
                "garbage memory.stat",
                None,
                with(
                    v2("/a"),
                    &[
                        ("/sys/fs/cgroup/a/memory.max", "1073741824\n"),
                        ("/sys/fs/cgroup/a/memory.stat", "inactive_file many\n"),
                    ],
                ),
                Err(&["/sys/fs/cgroup/a/memory.stat", "`inactive_file many`"]),
            ),
            (
                "garbage memory.limit_in_bytes",
                None,
                with(
                    hybrid(),
                    &[("/sys/fs/cgroup/memory/process_api/x/memory.limit_in_bytes", "9e9\n")],
                ),
                Err(&["/sys/fs/cgroup/memory/process_api/x/memory.limit_in_bytes", "`9e9`"]),
            ),
            (
                "garbage MemAvailable",
                None,
                vec![file(MEMINFO, "MemAvailable:   many kB\n")],
                Err(&["/proc/meminfo", "`MemAvailable: many kB`: expected a number of kB"]),
            ),
            (
                "garbage RLIMIT_AS",
                None,
                vec![file(LIMITS, "Max address space         lots      unlimited     bytes\n")],
                Err(&["/proc/self/limits", "the soft limit \"lots\" is not a number of bytes or `unlimited`"]),
            ),
            (
                "garbage VmSize",
                None,
                vec![limits(Some(G), None), file(STATUS, "VmSize:\t 12 MB\n")],
                Err(&["/proc/self/status", "`VmSize: 12 MB`"]),
            ),
            (
                "garbage /proc/self/cgroup",
                None,
                vec![file(PROC_CGROUP, "nonsense\n")],
                Err(&["/proc/self/cgroup", "`nonsense`: expected `ID:CONTROLLERS:PATH`"]),
            ),
            (
                "garbage mountinfo",
                None,
                vec![file(PROC_CGROUP, "0::/\n"), file(MOUNTINFO, "what\n")],
                Err(&["/proc/self/mountinfo", "`what`: not a mountinfo line"]),
            ),
        ];
        for (name, env, files, want) in cases {
            let got = MemoryLimit::from_files(env, &machine(&files));
            match (got, want) {
                (Ok(limit), Ok((bytes, words))) => {
                    assert_eq!(limit.bytes, bytes, "{name}: {}", limit.source);
                    for word in words {
                        assert!(
                            limit.source.contains(word),
                            "{name}: {word}: {}",
                            limit.source
                        );
                    }
                }
                (Err(e), Err(words)) => {
                    let msg = e.to_string();
                    for word in words {
                        assert!(msg.contains(word), "{name}: {word}: {msg}");
                    }
                }
                (got, want) => panic!("{name}: got {got:?}, want {want:?}"),
            }
        }
    }

    #[test]
    fn the_process_cgroups_are_found_in_each_hierarchy() {
        assert_eq!(
            memory_cgroups(HYBRID_CGROUP, Some(HYBRID_MOUNTS)).expect("parses"),
            vec![
                MemoryCgroup {
                    version: CgroupVersion::V1,
                    dir: PathBuf::from("/sys/fs/cgroup/memory/process_api/x"),
                    mount: PathBuf::from("/sys/fs/cgroup/memory"),
                },
                MemoryCgroup {
                    version: CgroupVersion::V2,
                    dir: PathBuf::from("/sys/fs/cgroup/unified"),
                    mount: PathBuf::from("/sys/fs/cgroup/unified"),
                },
            ]
        );
        // Mounted nowhere: nothing.
        assert_eq!(
            memory_cgroups("4:memory:/x\n", Some(V2_MOUNT)).expect("parses"),
            vec![]
        );
    }

    /// The refusal names the limit that bound, its figures and the way out.
    #[test]
    fn the_refusal_names_the_limit_that_bound() {
        let files = [meminfo(), limits(Some(4_096_000_000), None), status()];
        let limit = MemoryLimit::from_files(None, &machine(&files)).expect("reads");
        let msg = limit
            .check("big.toml: fields `patients` = 3000", 20 * G, "3 policies")
            .expect_err("over")
            .to_string();
        assert_eq!(
            msg,
            "big.toml: fields `patients` = 3000: needs about 20.0 GiB of memory (3 policies), more than the 3.7 GiB of the process's address-space limit (RLIMIT_AS: 3.8 GiB less the 100.0 MiB already mapped, VmSize); to run it, give it more memory (a bigger machine, a higher limit); to plan for another machine, set AUCMDP_MEMORY_LIMIT (such as AUCMDP_MEMORY_LIMIT=256G), which replaces the measured limits"
        );
    }

    /// This machine's own files read without an error, and give
    /// MemAvailable at least.
    #[test]
    fn this_machine_reads() {
        let read = |path: &Path| std::fs::read_to_string(path).ok();
        let limits = MemoryLimit::measured(&read).expect("this machine's files read");
        if Path::new(MEMINFO).exists() {
            assert!(
                limits.iter().any(|l| l.source.contains("MemAvailable")),
                "{limits:?}"
            );
        }
    }
}
