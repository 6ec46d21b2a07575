//! Process-wide settings that decide how fast tensor work runs on a small CPU, chosen from
//! `fowm learn profile` measurements (docs/learner-speed.md):
//!
//! - **Allocator.** libtorch frees a tensor's memory as soon as it is dropped; glibc hands blocks
//!   above its mmap threshold straight back to the kernel, so every update faults the same
//!   hundreds of megabytes in again (about a third of the time in the kernel).
//!   [`tune_allocator`] keeps freed memory in the process instead.
//! - **OpenMP waiting.** libgomp's threads spin for a while at every barrier. Idle, that saves a
//!   wake-up; beside the sim, the cameras and the recorder it steals their core and makes every
//!   update several times slower. [`openmp_env`] names the wait policy that wins in both cases;
//!   it must be in the environment before libgomp loads, so a command that does tensor work
//!   re-executes itself with it once at start-up.
//! - **Threads per part.** The convolutions gain from both cores; the small matmuls of the heads
//!   gain nothing and pay a barrier per op. With a [`ThreadSplit`] the heads run on one thread
//!   and the encoders on all, switched around each encoder call ([`AllThreads`]); heads wide
//!   enough to gain ([`WIDE`], the paper's sizes) get all threads too.
//!
//! Each setting is left alone where the user set its environment variable.

use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::OnceLock;

/// The allocator settings [`prepare_process`] made, for [`RuntimeReport`].
static ALLOCATOR: OnceLock<Vec<&'static str>> = OnceLock::new();

/// glibc's malloc: blocks up to 32 MiB (its largest mmap threshold) come from the heap, freed
/// memory is never trimmed back to the kernel, and the heap grows 512 MiB at a time. Variables
/// the user set (`MALLOC_MMAP_THRESHOLD_`, `MALLOC_TRIM_THRESHOLD_`, `MALLOC_TOP_PAD_`,
/// `MALLOC_MMAP_MAX_`) win. Returns the settings made, for logs.
pub fn tune_allocator() -> Vec<&'static str> {
    let mut made = Vec::new();
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let settings: [(&str, libc::c_int, libc::c_int, &str); 3] = [
            (
                "MALLOC_MMAP_THRESHOLD_",
                libc::M_MMAP_THRESHOLD,
                32 << 20,
                "mmap threshold 32 MiB",
            ),
            (
                "MALLOC_TRIM_THRESHOLD_",
                libc::M_TRIM_THRESHOLD,
                libc::c_int::MAX,
                "no trimming",
            ),
            (
                "MALLOC_TOP_PAD_",
                libc::M_TOP_PAD,
                512 << 20,
                "heap grows by 512 MiB",
            ),
        ];
        for (env, param, value, what) in settings {
            if std::env::var_os(env).is_none() {
                // SAFETY: mallopt only changes allocator parameters; it is called before any
                // thread of ours exists, and glibc serialises it against allocations anyway.
                if unsafe { libc::mallopt(param, value) } == 1 {
                    made.push(what);
                }
            }
        }
    }
    made
}

/// The OpenMP environment fowm runs under unless the user set one: `GOMP_SPINCOUNT`, the spins a
/// waiting libgomp thread makes before it sleeps. 0 (`OMP_WAIT_POLICY=passive`'s count) measured
/// fastest under load and, with [`ThreadSplit`] keeping the heads off OpenMP, costs nothing idle.
/// Empty when the user set any of the variables involved.
pub fn openmp_env() -> Vec<(&'static str, &'static str)> {
    let user_set = ["OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "KMP_BLOCKTIME"]
        .iter()
        .any(|v| std::env::var_os(v).is_some());
    if user_set {
        Vec::new()
    } else {
        OPENMP_DEFAULTS.to_vec()
    }
}

/// What [`openmp_env`] sets where the user set nothing.
const OPENMP_DEFAULTS: [(&str, &str); 1] = [("GOMP_SPINCOUNT", "0")];

/// Intra-op threads for the encoders and for everything else.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreadSplit {
    /// Threads for convolutions (forward and backward).
    pub encoder: i32,
    /// Threads for the heads, losses, optimiser and planner.
    pub heads: i32,
}

static ENCODER: AtomicI32 = AtomicI32::new(0);
static HEADS: AtomicI32 = AtomicI32::new(0);

impl ThreadSplit {
    /// All of libtorch's threads for the encoders, one for the rest.
    pub fn default_for_this_machine() -> Self {
        ThreadSplit {
            encoder: tch::get_num_threads().max(1),
            heads: 1,
        }
    }

    /// Makes this the process's split (libtorch's threads become `heads` until an encoder call).
    pub fn apply(self) {
        ENCODER.store(self.encoder, Ordering::SeqCst);
        HEADS.store(self.heads, Ordering::SeqCst);
        tch::set_num_threads(self.heads);
    }

    /// The split in force, if any.
    pub fn current() -> Option<Self> {
        let (encoder, heads) = (ENCODER.load(Ordering::SeqCst), HEADS.load(Ordering::SeqCst));
        (encoder > 0 && heads > 0).then_some(ThreadSplit { encoder, heads })
    }

    /// Back to one thread count for everything (`threads`).
    pub fn clear(threads: i32) {
        ENCODER.store(0, Ordering::SeqCst);
        HEADS.store(0, Ordering::SeqCst);
        tch::set_num_threads(threads);
    }
}

/// Matmul work (rows × width) from which the heads gain from more than one thread: the paper's
/// update (1,280 rows of 512) and plan (563 of 512) do; the `cpu` config's (320 of 128, 141 of
/// 128) do not.
pub const WIDE: i64 = 100_000;

/// While alive, libtorch uses all its threads, the encoders' count (when a [`ThreadSplit`] is
/// in force).
#[derive(Debug)]
pub struct AllThreads {
    restore: Option<i32>,
}

impl AllThreads {
    /// All threads for work of `rows` rows of `width` when that is at least [`WIDE`]; else
    /// nothing changes.
    pub fn for_work(rows: i64, width: i64) -> Self {
        if rows.saturating_mul(width) >= WIDE {
            AllThreads::enter()
        } else {
            AllThreads { restore: None }
        }
    }

    /// Switches to all threads until dropped.
    pub fn enter() -> Self {
        match ThreadSplit::current() {
            Some(s) if s.encoder != s.heads => {
                tch::set_num_threads(s.encoder);
                AllThreads {
                    restore: Some(s.heads),
                }
            }
            _ => AllThreads { restore: None },
        }
    }
}

impl Drop for AllThreads {
    fn drop(&mut self) {
        if let Some(n) = self.restore {
            tch::set_num_threads(n);
        }
    }
}

/// `FOWM_RUNTIME=plain` turns every setting here off (libtorch's and glibc's defaults), for
/// comparisons; anything else, or unset, turns them on.
pub fn tuned() -> bool {
    std::env::var("FOWM_RUNTIME").map_or(true, |v| v != "plain")
}

/// Marks a process that already re-executed itself with [`openmp_env`].
const REEXEC_MARK: &str = "FOWM_OPENMP_SET";

/// What a binary calls first thing in `main`, before any thread exists: tunes the allocator and,
/// for a command that does tensor work (`tensor_work`) when libgomp's environment is not yet
/// what [`openmp_env`] asks for, re-executes the program with it (once; libgomp reads it only as
/// it loads, and a second start costs about as much as the first, so other commands skip it).
/// Then applies the default [`ThreadSplit`]. Does nothing under `FOWM_RUNTIME=plain`.
pub fn prepare_process(tensor_work: bool) {
    if !tuned() {
        return;
    }
    let _ = ALLOCATOR.set(tune_allocator());
    let env = openmp_env();
    if tensor_work && !env.is_empty() && std::env::var_os(REEXEC_MARK).is_none() {
        #[cfg(unix)]
        if let Ok(exe) = std::env::current_exe() {
            use std::os::unix::process::CommandExt;
            let mut args = std::env::args_os();
            let argv0 = args.next();
            let mut cmd = std::process::Command::new(exe);
            if let Some(a0) = argv0 {
                cmd.arg0(a0);
            }
            cmd.args(args).env(REEXEC_MARK, "1");
            for (k, v) in &env {
                cmd.env(k, v);
            }
            // Only returns on failure; then run on with libgomp's defaults.
            let _ = cmd.exec();
        }
    }
    ThreadSplit::default_for_this_machine().apply();
}

/// What this process runs under, as `fowm learn devices` shows it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RuntimeReport {
    /// False under `FOWM_RUNTIME=plain`.
    pub tuned: bool,
    /// The allocator settings made at start-up (none where the user set them, or untuned).
    pub allocator: Vec<String>,
    /// The OpenMP wait settings in the environment libgomp read (`NAME=value`).
    pub openmp: Vec<String>,
    /// Threads for the encoders and for the rest, when split.
    pub threads: Option<(i32, i32)>,
}

impl RuntimeReport {
    /// This process's settings.
    pub fn current() -> Self {
        RuntimeReport {
            tuned: tuned(),
            allocator: ALLOCATOR
                .get()
                .map(|v| v.iter().map(|s| s.to_string()).collect())
                .unwrap_or_default(),
            openmp: ["OMP_WAIT_POLICY", "GOMP_SPINCOUNT"]
                .iter()
                .filter_map(|k| std::env::var(k).ok().map(|v| format!("{k}={v}")))
                .collect(),
            threads: ThreadSplit::current().map(|s| (s.encoder, s.heads)),
        }
    }
}

/// Gives a new thread that runs tensor work the split's thread count for the heads (OpenMP's
/// thread count is per thread, and a new one starts at libgomp's default).
pub fn enter_thread() {
    if let Some(s) = ThreadSplit::current() {
        tch::set_num_threads(s.heads);
    }
}

/// The variables [`prepare_process`] added to this process's environment when it re-executed
/// it (none where it did not), so that child processes can be run without them.
pub fn added_env() -> Vec<(&'static str, &'static str)> {
    if std::env::var_os(REEXEC_MARK).is_none() {
        return Vec::new();
    }
    let mut v = vec![(REEXEC_MARK, "1")];
    v.extend(OPENMP_DEFAULTS);
    v
}
