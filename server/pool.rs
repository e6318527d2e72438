//! The global rayon pool that designs, charts and LMI searches run on (every `rayon::join`,
//! `par_iter` and [`crate::api`]'s `on_pool`), built once at start-up with **one worker per
//! CPU, each pinned to its own CPU** of the process's allowed set.
//!
//! **Why pin.** A design forks small, independent solves (a chart's criteria, its grid
//! points, φ2d candidates) that take 0.1–2 ms each. A worker that slept through an idle
//! period is woken by the busy one when work appears; a scheduler that packs wakees onto busy
//! CPUs (this machine's guest kernel does: `sched_vcpu_pack`) then runs it on the waker's CPU,
//! behind the waker, until a time slice or load balancing moves it — the fork runs
//! serially. Measured on the 2-core VM (a probe: `rayon::join` of a 4 ms task after 30 ms
//! idle, when the other half started): 2.4–2.6 ms later unpinned, 0.09 ms pinned. Route A's
//! design over HTTP, one request every 30 ms: median 6.2 → 4.9 ms and 6.9 → 6.4 ms in two
//! pairs of runs (back to back, with no idle time, 3.2 → 3.1 ms). With work stealing a pinned
//! worker costs little when its CPU is busy with something else: the others take its share.
//!
//! **When not.** `FTSMC_PIN_THREADS=0` (or `false`, `no`, `off`) builds the pool unpinned, as
//! does a pool with more workers than allowed CPUs (`RAYON_NUM_THREADS` above the CPU count,
//! which rayon honours as usual) and any platform but Linux. The outcome is returned (and
//! logged by `serve`), never an error: an unpinned pool gives the same results, only later.

/// How the global pool was set up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PoolSetup {
    /// Worker threads.
    pub threads: usize,
    /// The CPU each worker is pinned to, in worker order (empty: not pinned).
    pub pinned_to: Vec<usize>,
    /// Why the workers are not pinned, when they are not.
    pub unpinned_because: Option<String>,
}

/// Whether `FTSMC_PIN_THREADS` (its value, if set) asks for pinning: anything but `0`,
/// `false`, `no` or `off` (any case) does.
fn pin_requested(value: Option<&str>) -> bool {
    value.is_none_or(|v| !matches!(v.trim().to_ascii_lowercase().as_str(), "0" | "false" | "no" | "off"))
}

/// The CPUs this process may run on, in increasing order (Linux: `sched_getaffinity`).
#[cfg(target_os = "linux")]
fn allowed_cpus() -> Option<Vec<usize>> {
    // SAFETY: `set` is a plain bit set of the size passed; sched_getaffinity writes into it
    // and touches nothing else; CPU_ISSET reads it within CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        let cpus: Vec<usize> = (0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect();
        (!cpus.is_empty()).then_some(cpus)
    }
}

/// Pin the calling thread to `cpu` (Linux: `sched_setaffinity` on the thread itself).
#[cfg(target_os = "linux")]
fn pin_current_thread(cpu: usize) -> bool {
    // SAFETY: as above; pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// The CPU of each of `threads` workers given the allowed CPUs, or why they stay unpinned.
fn plan(threads: usize, allowed: Option<&[usize]>, requested: bool) -> Result<Vec<usize>, String> {
    if !requested {
        return Err("FTSMC_PIN_THREADS asks for an unpinned pool".into());
    }
    let Some(allowed) = allowed else {
        return Err("the allowed CPUs are not known on this platform".into());
    };
    if threads > allowed.len() {
        return Err(format!("{threads} workers for {} allowed CPUs", allowed.len()));
    }
    Ok(allowed[..threads].to_vec())
}

/// Build rayon's global pool as the module doc says. Call it once, first thing in `main`,
/// before anything uses rayon; a pool that already exists is left as it is (and reported).
pub fn init_global_pool() -> PoolSetup {
    let builder = rayon::ThreadPoolBuilder::new().thread_name(|i| format!("ftsmc-pool-{i}"));
    // rayon's own choice of size: RAYON_NUM_THREADS when a positive number, else the CPUs
    // available to the process.
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get));
    let requested = pin_requested(std::env::var("FTSMC_PIN_THREADS").ok().as_deref());
    #[cfg(target_os = "linux")]
    let allowed = allowed_cpus();
    #[cfg(not(target_os = "linux"))]
    let allowed: Option<Vec<usize>> = None;
    let mut setup = PoolSetup { threads, pinned_to: Vec::new(), unpinned_because: None };
    let builder = match plan(threads, allowed.as_deref(), requested) {
        Ok(cpus) => {
            setup.pinned_to = cpus.clone();
            builder.num_threads(threads).start_handler(move |i| {
                // A refused pin leaves that worker unpinned: the same results, only later.
                #[cfg(target_os = "linux")]
                if let Some(&cpu) = cpus.get(i) {
                    let _ = pin_current_thread(cpu);
                }
                #[cfg(not(target_os = "linux"))]
                let _ = (i, &cpus);
            })
        }
        Err(why) => {
            setup.unpinned_because = Some(why);
            builder.num_threads(threads)
        }
    };
    if let Err(e) = builder.build_global() {
        setup.pinned_to.clear();
        setup.unpinned_because = Some(format!("the global pool already existed ({e})"));
    }
    let _ = SETUP.set(setup.clone());
    setup
}

/// What [`init_global_pool`] did (None before it ran), e.g. for the server's start-up log,
/// which is set up after the pool.
pub fn setup() -> Option<&'static PoolSetup> {
    SETUP.get()
}

static SETUP: std::sync::OnceLock<PoolSetup> = std::sync::OnceLock::new();

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_switch_reads_the_usual_spellings() {
        assert!(pin_requested(None));
        for on in ["1", "yes", "true", "on", ""] {
            assert!(pin_requested(Some(on)), "{on:?}");
        }
        for off in ["0", "false", "FALSE", " no ", "Off"] {
            assert!(!pin_requested(Some(off)), "{off:?}");
        }
    }

    /// One CPU per worker from the allowed set, in order (a cpuset need not start at 0); no
    /// pinning with more workers than CPUs, without the set, or when switched off.
    #[test]
    fn each_worker_gets_its_own_allowed_cpu() {
        assert_eq!(plan(2, Some(&[4, 6, 7]), true), Ok(vec![4, 6]));
        assert_eq!(plan(3, Some(&[4, 6, 7]), true), Ok(vec![4, 6, 7]));
        assert!(plan(4, Some(&[4, 6, 7]), true).is_err());
        assert!(plan(2, None, true).is_err());
        assert!(plan(2, Some(&[0, 1]), false).is_err());
    }
}
