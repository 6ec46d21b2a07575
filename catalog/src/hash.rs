//! Content hashes: how the catalog knows an episode file is the one it indexed.

use std::io::Read;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::{CatalogError, Result};

/// `sha256:<hex>` of a file's bytes, read in 1 MiB blocks so large episodes need no large buffer.
pub fn file_hash(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).map_err(|e| CatalogError::io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(|e| CatalogError::io(path, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(format!("sha256:{}", hex::encode(h.finalize())))
}

/// `sha256:<hex>` of bytes already in memory: the same value [`file_hash`] gives for a file
/// holding them, for readers that need the bytes anyway and should not read the file twice.
pub fn bytes_hash(bytes: &[u8]) -> String {
    format!("sha256:{}", hex::encode(Sha256::digest(bytes)))
}

/// `sha256:<hex>` over an ordered list of (episode id, episode content hash) pairs: the identity of
/// a subset. Changing, adding, removing or reordering any episode changes it.
pub fn members_hash<'a>(members: impl IntoIterator<Item = (&'a str, Option<&'a str>)>) -> String {
    let mut h = Sha256::new();
    for (id, content) in members {
        h.update(id.as_bytes());
        h.update(b"\t");
        h.update(content.unwrap_or("-").as_bytes());
        h.update(b"\n");
    }
    format!("sha256:{}", hex::encode(h.finalize()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_hash_matches_known_digest() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x");
        std::fs::write(&p, b"abc").unwrap();
        assert_eq!(
            file_hash(&p).unwrap(),
            "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(bytes_hash(b"abc"), file_hash(&p).unwrap());
        let err = file_hash(&dir.path().join("nope")).unwrap_err().to_string();
        assert!(err.contains("nope"), "{err}");
    }

    #[test]
    fn members_hash_depends_on_order_and_content() {
        let a = members_hash([("A", Some("h1")), ("B", Some("h2"))]);
        assert_ne!(a, members_hash([("B", Some("h2")), ("A", Some("h1"))]));
        assert_ne!(a, members_hash([("A", Some("h1")), ("B", Some("h3"))]));
        assert_ne!(a, members_hash([("A", Some("h1"))]));
        assert_eq!(a, members_hash([("A", Some("h1")), ("B", Some("h2"))]));
    }
}
