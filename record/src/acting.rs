//! The machine-wide claim of a process that drives an arm in real time, and the wait that
//! batch work (offline pretraining) does while such a claim is held.
//!
//! A control loop paced by the wall clock has one slot per control period to observe, plan
//! and send. A pretraining job on the same machine takes cores, caches and memory bandwidth
//! from it, and its steps start to overrun (docs/results.md counts them per method). So an
//! episode on a paced rig (a real arm, or the sim on its wall clock) holds an [`ActingClaim`]
//! while it runs, and a [`TrainingYield`] that finds one held waits until it is released.
//!
//! The claim is an advisory `flock` on one file shared by every fowm process on the machine:
//! actors take it shared (several can act at once), a trainer probes it exclusive between
//! updates and lets go at once, so trainers never wait for each other. Acting never waits for
//! training: a claim that cannot be taken within a second (a trainer's probe lasts
//! microseconds) is given up with a warning, and the episode runs anyway. Where the lock file
//! cannot be opened, both sides go on without it.
//!
//! The file is `fowm-acting.lock` in the system's temporary directory, or the path in
//! `FOWM_ACTING_LOCK`; `FOWM_ACTING_LOCK=off` turns the claim and the wait off.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use fowm_catalog::ownership::{try_flock, unlock, Flock};

/// The environment variable that names the lock file, or `off`.
pub const LOCK_ENV: &str = "FOWM_ACTING_LOCK";

/// How long an actor tries to take its claim before it acts without one.
const CLAIM_PATIENCE: Duration = Duration::from_secs(1);

/// How often a waiting trainer looks again (and at its stop request).
const YIELD_POLL: Duration = Duration::from_millis(50);

/// How long a trainer's probe that finds the file locked keeps trying before it reads the
/// lock as an actor's claim: another trainer's probe holds it for microseconds, so two
/// probes that meet must not read as acting, while an actor holds it for a whole episode.
const PROBE_PATIENCE: Duration = Duration::from_millis(50);

/// The lock file this process uses: `None` when `FOWM_ACTING_LOCK=off`.
pub fn lock_path() -> Option<PathBuf> {
    match std::env::var_os(LOCK_ENV) {
        Some(v) if v == "off" => None,
        Some(v) if !v.is_empty() => Some(PathBuf::from(v)),
        _ => Some(std::env::temp_dir().join("fowm-acting.lock")),
    }
}

/// Opens (creating if needed) the lock file; any user may use it, so it is made writable by
/// all where this process creates it, and opened read-only where it cannot be written (a
/// `flock` needs no write access).
fn open(path: &Path) -> std::io::Result<File> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    match std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o666)
        .open(path)
    {
        Ok(f) => {
            // The umask narrowed the mode: widen it, best effort (another user's file cannot
            // be changed, and need not be).
            let _ = f.set_permissions(std::fs::Permissions::from_mode(0o666));
            Ok(f)
        }
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => File::open(path),
        Err(e) => Err(e),
    }
}

/// Tries to take a `flock` of `kind` on `file` for up to `patience`, every millisecond:
/// `Ok(false)` when it stayed held by another open file all that time.
fn try_flock_for(file: &File, kind: Flock, patience: Duration) -> std::io::Result<bool> {
    let start = Instant::now();
    loop {
        match try_flock(file, kind)? {
            false if start.elapsed() < patience => std::thread::sleep(Duration::from_millis(1)),
            taken => return Ok(taken),
        }
    }
}

/// A held claim: released when dropped.
#[derive(Debug)]
pub struct ActingClaim {
    file: Option<File>,
}

impl ActingClaim {
    /// Claims the machine for acting in real time, through the lock file at `path` (`None`:
    /// no claim). Waits at most a second; a claim it cannot take, or a lock file it cannot
    /// open, is logged and the returned claim holds nothing. It never fails: acting must not
    /// depend on it.
    pub fn take(path: Option<&Path>) -> ActingClaim {
        let Some(path) = path else {
            return ActingClaim { file: None };
        };
        let file = match open(path) {
            Ok(f) => f,
            Err(e) => {
                log::warn!(
                    "acting without a claim: cannot open {}: {e}",
                    path.display()
                );
                return ActingClaim { file: None };
            }
        };
        match try_flock_for(&file, Flock::Shared, CLAIM_PATIENCE) {
            Ok(true) => ActingClaim { file: Some(file) },
            Ok(false) => {
                log::warn!(
                    "acting without a claim: {} stayed locked for {CLAIM_PATIENCE:?}",
                    path.display()
                );
                ActingClaim { file: None }
            }
            Err(e) => {
                log::warn!("acting without a claim: flock {}: {e}", path.display());
                ActingClaim { file: None }
            }
        }
    }

    /// Whether the claim is held (false when it was turned off or could not be taken).
    pub fn held(&self) -> bool {
        self.file.is_some()
    }
}

/// What a batch job holds to give way to acting: the lock file, opened once.
#[derive(Debug)]
pub struct TrainingYield {
    file: Option<File>,
    /// Time spent waiting so far.
    pub waited: Duration,
}

impl TrainingYield {
    /// Opens the lock file at `path` (`None`, or a file that cannot be opened: a yield that
    /// never waits; the latter is logged).
    pub fn new(path: Option<&Path>) -> TrainingYield {
        let file = path.and_then(|p| match open(p) {
            Ok(f) => Some(f),
            Err(e) => {
                log::warn!(
                    "training will not give way to acting: cannot open {}: {e}",
                    p.display()
                );
                None
            }
        });
        TrainingYield {
            file,
            waited: Duration::ZERO,
        }
    }

    /// Whether any process holds an acting claim now. A lock held only briefly (another
    /// trainer probing at the same moment) is not a claim: the probe tries again for up to
    /// [`PROBE_PATIENCE`] before it answers yes.
    pub fn acting_elsewhere(&self) -> bool {
        let Some(f) = self.file.as_ref() else {
            return false;
        };
        match try_flock_for(f, Flock::Exclusive, PROBE_PATIENCE) {
            Ok(true) => {
                unlock(f);
                false
            }
            Ok(false) => true,
            // A lock that cannot be probed cannot make training wait.
            Err(_) => false,
        }
    }

    /// Returns once no process holds an acting claim, or as soon as `stop` is set; how long
    /// it waited (also added to [`TrainingYield::waited`]). `on_wait` is called once when a
    /// wait begins, so that the job can say why it paused.
    pub fn wait(&mut self, stop: &AtomicBool, on_wait: impl FnOnce()) -> Duration {
        if !self.acting_elsewhere() {
            return Duration::ZERO;
        }
        on_wait();
        let start = Instant::now();
        while self.acting_elsewhere() && !stop.load(Ordering::SeqCst) {
            std::thread::sleep(YIELD_POLL);
        }
        let d = start.elapsed();
        self.waited += d;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::sync::Arc;

    fn lock_in(dir: &tempfile::TempDir) -> PathBuf {
        dir.path().join("acting.lock")
    }

    #[test]
    fn a_trainer_waits_while_an_actor_holds_its_claim_and_goes_on_when_it_ends() {
        let dir = tempfile::tempdir().unwrap();
        let path = lock_in(&dir);
        let claim = ActingClaim::take(Some(&path));
        assert!(claim.held());
        let (tx, rx) = mpsc::channel();
        let p = path.clone();
        let trainer = std::thread::spawn(move || {
            let mut y = TrainingYield::new(Some(&p));
            let mut said = false;
            y.wait(&AtomicBool::new(false), || said = true);
            tx.send(said).unwrap();
        });
        // Still waiting while the claim is held.
        assert!(rx.recv_timeout(Duration::from_millis(300)).is_err());
        drop(claim);
        let said = rx.recv_timeout(Duration::from_secs(10)).unwrap();
        assert!(said, "a wait that happened is announced");
        trainer.join().unwrap();
    }

    #[test]
    fn no_claim_no_wait_and_trainers_do_not_wait_for_each_other() {
        let dir = tempfile::tempdir().unwrap();
        let path = lock_in(&dir);
        let mut a = TrainingYield::new(Some(&path));
        let mut b = TrainingYield::new(Some(&path));
        let stop = AtomicBool::new(false);
        for _ in 0..100 {
            assert_eq!(a.wait(&stop, || panic!("no actor")), Duration::ZERO);
            assert_eq!(b.wait(&stop, || panic!("no actor")), Duration::ZERO);
        }
        assert!(!a.acting_elsewhere());
    }

    #[test]
    fn a_lock_held_for_a_moment_by_another_trainer_is_not_a_claim() {
        let dir = tempfile::tempdir().unwrap();
        let path = lock_in(&dir);
        let mut trainer = TrainingYield::new(Some(&path));
        // Another trainer's probe, stretched to 2 ms so that ours surely meets it.
        let other = open(&path).unwrap();
        assert!(try_flock(&other, Flock::Exclusive).unwrap());
        let (tx, rx) = mpsc::channel();
        let t = std::thread::spawn(move || {
            tx.send(()).unwrap();
            std::thread::sleep(Duration::from_millis(2));
            unlock(&other);
        });
        rx.recv().unwrap();
        let stop = AtomicBool::new(false);
        assert_eq!(
            trainer.wait(&stop, || panic!("a probe is not acting")),
            Duration::ZERO
        );
        t.join().unwrap();
    }

    #[test]
    fn actors_share_the_claim_and_a_stop_request_ends_the_wait() {
        let dir = tempfile::tempdir().unwrap();
        let path = lock_in(&dir);
        let one = ActingClaim::take(Some(&path));
        let two = ActingClaim::take(Some(&path));
        assert!(one.held() && two.held(), "two actors act at once");
        drop(one);
        let mut y = TrainingYield::new(Some(&path));
        assert!(y.acting_elsewhere(), "the second actor still holds it");
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let setter = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            s.store(true, Ordering::SeqCst);
        });
        let mut said = false;
        y.wait(&stop, || said = true);
        setter.join().unwrap();
        assert!(said);
        assert!(
            y.acting_elsewhere(),
            "it returned for the stop, not for the actor"
        );
        drop(two);
        assert!(!y.acting_elsewhere());
    }

    #[test]
    fn turned_off_or_unopenable_it_neither_claims_nor_waits() {
        let off = ActingClaim::take(None);
        assert!(!off.held());
        let bad = Path::new("/nonexistent-dir-for-fowm/acting.lock");
        assert!(!ActingClaim::take(Some(bad)).held());
        let mut y = TrainingYield::new(Some(bad));
        assert!(!y.acting_elsewhere());
        assert_eq!(
            y.wait(&AtomicBool::new(false), || panic!("nothing to wait for")),
            Duration::ZERO
        );
        assert!(!TrainingYield::new(None).acting_elsewhere());
    }
}
