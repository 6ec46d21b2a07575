//! Copying an episode file to another folder (a lab's storage, a training machine) so that the
//! copy is either complete and verified or not there at all: bytes go to a hidden temporary file
//! beside the destination, hashed as they are written, synced to disk, and only renamed into
//! place when their hash is the one the catalog recorded. A copy cut short (a crash, SIGKILL, a
//! full disk) leaves at most that hidden temporary file, which the next copy into the folder
//! clears away, and never a wrong file under the real name.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::hash::file_hash;
use crate::{CatalogError, Result};

/// Names of temporary copies start with this (hidden: `verify` and listings skip them).
pub const TEMP_PREFIX: &str = ".fowm-copy-";

/// What [`copy_verified`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Copied {
    /// The destination already held the right bytes; nothing was written.
    AlreadyThere,
    /// The file was copied; this many bytes.
    Bytes(u64),
}

/// Copies `src` to `dest` unless `dest` already has `expected` as its hash. The source must hash
/// to `expected`; a destination holding other bytes is refused (never overwritten), naming it.
pub fn copy_verified(src: &Path, dest: &Path, expected: &str) -> Result<Copied> {
    if dest.exists() {
        let there = file_hash(dest)?;
        if there == expected {
            return Ok(Copied::AlreadyThere);
        }
        return Err(CatalogError::Transfer(format!(
            "{} exists with hash {there}, not the {expected} being copied there from {}; \
             nothing was overwritten (move it aside if it is stale)",
            dest.display(),
            src.display()
        )));
    }
    let dir = dest
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| CatalogError::io(dir, e))?;
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!("{TEMP_PREFIX}{}-{name}", std::process::id()));
    let out = write_hashed(src, &tmp);
    let (bytes, actual) = match out {
        Ok(v) => v,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
    };
    if actual != expected {
        let _ = std::fs::remove_file(&tmp);
        return Err(CatalogError::Transfer(format!(
            "{} has hash {actual}, but the catalog recorded {expected}: the file changed after it \
             was catalogued (run `fowm catalog verify`); it was not copied",
            src.display()
        )));
    }
    // A concurrent copy of the same episode may have won the race: same bytes, same name.
    std::fs::rename(&tmp, dest).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        CatalogError::io(dest, e)
    })?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| CatalogError::io(dir, e))?;
    Ok(Copied::Bytes(bytes))
}

fn write_hashed(src: &Path, tmp: &Path) -> Result<(u64, String)> {
    let mut input = File::open(src).map_err(|e| CatalogError::io(src, e))?;
    let mut output = File::options()
        .write(true)
        .create_new(true)
        .open(tmp)
        .map_err(|e| CatalogError::io(tmp, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut total = 0u64;
    loop {
        let n = input.read(&mut buf).map_err(|e| CatalogError::io(src, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        output
            .write_all(&buf[..n])
            .map_err(|e| CatalogError::io(tmp, e))?;
        total += n as u64;
    }
    output.sync_all().map_err(|e| CatalogError::io(tmp, e))?;
    Ok((total, format!("sha256:{}", hex::encode(h.finalize()))))
}

/// Removes temporary copies that processes no longer running left under `dir` (recursively).
pub fn clear_stale(dir: &Path) -> Result<usize> {
    let mut removed = 0;
    let mut stack: Vec<PathBuf> = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = match std::fs::read_dir(&d) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(CatalogError::io(&d, e)),
        };
        for entry in entries {
            let entry = entry.map_err(|e| CatalogError::io(&d, e))?;
            let path = entry.path();
            let name = entry.file_name().to_string_lossy().into_owned();
            let ty = entry.file_type().map_err(|e| CatalogError::io(&path, e))?;
            if ty.is_dir() {
                stack.push(path);
                continue;
            }
            let Some(pid) = name
                .strip_prefix(TEMP_PREFIX)
                .and_then(|r| r.split('-').next())
                .and_then(|p| p.parse::<i32>().ok())
            else {
                continue;
            };
            // SAFETY: signal 0 only asks whether the process exists.
            let alive = pid == std::process::id() as i32 || unsafe { libc::kill(pid, 0) == 0 };
            if !alive && std::fs::remove_file(&path).is_ok() {
                removed += 1;
            }
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hash::bytes_hash;

    #[test]
    fn a_copy_is_verified_and_never_overwrites_other_bytes() {
        let d = tempfile::tempdir().unwrap();
        let src = d.path().join("a.mcap");
        std::fs::write(&src, b"episode bytes").unwrap();
        let h = bytes_hash(b"episode bytes");
        let dest = d.path().join("lab/st1/a.mcap");
        assert_eq!(copy_verified(&src, &dest, &h).unwrap(), Copied::Bytes(13));
        assert_eq!(std::fs::read(&dest).unwrap(), b"episode bytes");
        assert_eq!(
            copy_verified(&src, &dest, &h).unwrap(),
            Copied::AlreadyThere
        );
        // The source changed since it was catalogued: refused, nothing written.
        let other = d.path().join("lab/st1/b.mcap");
        let e = copy_verified(&src, &other, &bytes_hash(b"old")).unwrap_err();
        assert!(
            e.to_string().contains("changed after it was catalogued"),
            "{e}"
        );
        assert!(!other.exists());
        // A different file already under the name: refused, kept.
        std::fs::write(&other, b"someone else's").unwrap();
        let e = copy_verified(&src, &other, &h).unwrap_err();
        assert!(e.to_string().contains("nothing was overwritten"), "{e}");
        assert_eq!(std::fs::read(&other).unwrap(), b"someone else's");
        let leftovers: Vec<_> = std::fs::read_dir(d.path().join("lab/st1"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(TEMP_PREFIX))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }

    #[test]
    fn temporary_copies_of_dead_processes_are_cleared() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("s")).unwrap();
        // No process has pid 2^22 + 1 (above the kernel's pid_max default).
        let dead = d.path().join(format!("s/{TEMP_PREFIX}4194305-a.mcap"));
        let mine = d
            .path()
            .join(format!("s/{TEMP_PREFIX}{}-b.mcap", std::process::id()));
        std::fs::write(&dead, b"x").unwrap();
        std::fs::write(&mine, b"x").unwrap();
        assert_eq!(clear_stale(d.path()).unwrap(), 1);
        assert!(!dead.exists() && mine.exists());
    }
}
