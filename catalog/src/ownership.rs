//! Who owns an episode file that is being written. A recorder holds an exclusive OS lock
//! (`flock`) on its episode file from the moment the file appears under its final name until the
//! catalog row says how the episode ended. Any other process can test that lock without
//! disturbing it: a `recording` row whose file is locked is live and must be left alone; one
//! whose file is not locked belongs to a process that is gone (killed, crashed, powered off: the
//! kernel drops the lock with the process), and only then may it be recovered.
//!
//! The lock lives on the file itself, so it needs no clean-up, cannot go stale, and works across
//! every process of a machine; over NFS, Linux maps it to the server's lock manager. How the
//! recorder, recovery, rebuild and export use it: docs/episode-files.md.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::Path;

/// An exclusive lock on an episode file, held while it lives. Clones of the writer's file handle
/// share it, so the writer can close its handle and keep the lock until the catalog is updated.
#[derive(Debug)]
pub struct EpisodeLock {
    /// Held only for its lock: the kernel releases it when the last handle closes.
    _file: File,
}

/// What a probe of an episode file found.
#[derive(Debug)]
pub enum Owner {
    /// Another process holds the file's lock: it is being written now.
    Live,
    /// No process holds it; the returned lock is now ours, so no one else starts on the file while
    /// we work on it.
    Gone(EpisodeLock),
}

/// Creates `path` (which must not exist) for writing and locks it before it appears under that
/// name: it is created under a hidden name beside it, locked, then linked into place, so no other
/// process ever sees it unlocked. Returns the file to write and the lock.
pub fn create_locked(path: &Path) -> std::io::Result<(File, EpisodeLock)> {
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("an episode file needs a file name"))?;
    let hidden = path.with_file_name(format!(".{}.creating", name.to_string_lossy()));
    let (file, lock) = lock_new(&hidden)?;
    // A hard link does not replace an existing file, as a rename would. File systems without
    // hard links (FAT, some network mounts) get a rename after a check instead.
    let placed = match std::fs::hard_link(&hidden, path) {
        Ok(()) => std::fs::remove_file(&hidden),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(e),
        Err(_) if path.exists() => Err(std::io::ErrorKind::AlreadyExists.into()),
        Err(_) => std::fs::rename(&hidden, path),
    };
    if let Err(e) = placed {
        let _ = std::fs::remove_file(&hidden);
        return Err(e);
    }
    Ok((file, lock))
}

/// Creates `path` (which must not exist) and locks it at once: for files made under a temporary
/// name and renamed into place while still locked.
pub fn lock_new(path: &Path) -> std::io::Result<(File, EpisodeLock)> {
    let file = File::options()
        .write(true)
        .read(true)
        .create_new(true)
        .open(path)?;
    if !try_lock(&file)? {
        return Err(std::io::Error::other(
            "a new file is locked by someone else",
        ));
    }
    let lock = EpisodeLock {
        _file: file.try_clone()?,
    };
    Ok((file, lock))
}

/// Tests whether a process holds the lock on `path`; when none does, takes it.
pub fn probe(path: &Path) -> std::io::Result<Owner> {
    let file = File::open(path)?;
    if try_lock(&file)? {
        Ok(Owner::Gone(EpisodeLock { _file: file }))
    } else {
        Ok(Owner::Live)
    }
}

/// Takes an exclusive `flock` on `file` without waiting: `Ok(false)` when another open file
/// holds one. The lock belongs to the open file description, so it is released when its last
/// handle closes, including when the process dies.
fn try_lock(file: &File) -> std::io::Result<bool> {
    try_flock(file, Flock::Exclusive)
}

/// The two kinds of `flock`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flock {
    /// Many open files may hold it at once; none while one holds [`Flock::Exclusive`].
    Shared,
    /// One open file holds it, and nothing else.
    Exclusive,
}

/// Takes a `flock` of `kind` on `file` without waiting (retrying an interrupted call):
/// `Ok(false)` when another open file holds a conflicting one.
pub fn try_flock(file: &File, kind: Flock) -> std::io::Result<bool> {
    let op = match kind {
        Flock::Shared => libc::LOCK_SH,
        Flock::Exclusive => libc::LOCK_EX,
    };
    loop {
        // SAFETY: flock takes a file descriptor we own for the duration of the call.
        let r = unsafe { libc::flock(file.as_raw_fd(), op | libc::LOCK_NB) };
        if r == 0 {
            return Ok(true);
        }
        let e = std::io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EWOULDBLOCK) => return Ok(false),
            Some(libc::EINTR) => continue,
            _ => return Err(e),
        }
    }
}

/// Releases the `flock` `file` holds (closing its last handle would too; this is sooner).
pub fn unlock(file: &File) {
    // SAFETY: as in `try_flock`.
    unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_UN) };
}

/// Whether a process is writing `path` now (holds its lock). A missing file is not live.
pub fn is_live(path: &Path) -> std::io::Result<bool> {
    match probe(path) {
        Ok(Owner::Live) => Ok(true),
        Ok(Owner::Gone(_)) => Ok(false),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_created_file_is_live_until_its_lock_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ep.mcap");
        let (file, lock) = create_locked(&path).unwrap();
        assert!(is_live(&path).unwrap());
        drop(file);
        // The writer's handle is closed; the kept lock still holds.
        assert!(is_live(&path).unwrap());
        drop(lock);
        assert!(!is_live(&path).unwrap());
        // No hidden file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("ep.mcap")]);
    }

    #[test]
    fn creating_over_an_existing_file_fails_and_leaves_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ep.mcap");
        std::fs::write(&path, b"keep me").unwrap();
        assert!(create_locked(&path).is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"keep me");
    }

    #[test]
    fn a_probe_that_finds_no_owner_holds_the_file_itself() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ep.mcap");
        std::fs::write(&path, b"x").unwrap();
        let Owner::Gone(mine) = probe(&path).unwrap() else {
            panic!("nobody held it")
        };
        assert!(matches!(probe(&path).unwrap(), Owner::Live));
        drop(mine);
        assert!(matches!(probe(&path).unwrap(), Owner::Gone(_)));
    }
}
