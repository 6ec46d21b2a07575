//! What every request handler shares: the catalog (one connection behind a lock, used from
//! blocking threads), the episode folder, the access rules, a small cache of episode timelines
//! so that dragging a slider does not read the file again for every frame, and a larger one of
//! thumbnails so that a page of episodes reads each file once, not on every visit.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use fowm_catalog::{Catalog, Home};
use fowm_record::episode::Timeline;

use crate::access::Access;
use crate::files::{confine, FileRefusal};
use crate::pages::PageError;

/// Timelines kept in memory at most.
const CACHED_TIMELINES: usize = 8;

/// Thumbnails kept in memory at most (a few pages of episodes' worth).
const CACHED_THUMBNAILS: usize = 512;

/// Values read from episode files, newest first, each valid while its file keeps the
/// modification time and length it had when read (a file still being recorded changes both).
struct FileCache<T> {
    entries: Vec<(PathBuf, SystemTime, u64, Arc<T>)>,
    capacity: usize,
}

impl<T> FileCache<T> {
    fn new(capacity: usize) -> Self {
        FileCache {
            entries: Vec::new(),
            capacity,
        }
    }

    fn get(&self, path: &PathBuf, stamp: SystemTime, len: u64) -> Option<Arc<T>> {
        self.entries
            .iter()
            .find(|(p, s, l, _)| p == path && *s == stamp && *l == len)
            .map(|e| e.3.clone())
    }

    fn put(&mut self, path: PathBuf, stamp: SystemTime, len: u64, value: Arc<T>) {
        self.entries.retain(|(p, _, _, _)| *p != path);
        self.entries.insert(0, (path, stamp, len, value));
        self.entries.truncate(self.capacity);
    }
}

/// The server's shared state.
pub struct AppState {
    /// The home the catalog belongs to.
    pub home: Home,
    /// The catalog.
    pub catalog: Mutex<Catalog>,
    /// The catalog's episode folder: the only place files are served from.
    pub episodes_dir: PathBuf,
    /// Who may read and write.
    pub access: Access,
    /// The curator named in forms unless the person types another name.
    pub curator: String,
    timelines: Mutex<FileCache<Timeline>>,
    thumbnails: Mutex<FileCache<Option<Vec<u8>>>>,
}

impl AppState {
    /// State over an opened catalog.
    pub fn new(home: Home, catalog: Catalog, access: Access, curator: String) -> Self {
        let episodes_dir = catalog.episodes_dir().to_path_buf();
        AppState {
            home,
            catalog: Mutex::new(catalog),
            episodes_dir,
            access,
            curator,
            timelines: Mutex::new(FileCache::new(CACHED_TIMELINES)),
            thumbnails: Mutex::new(FileCache::new(CACHED_THUMBNAILS)),
        }
    }

    /// Runs `f` with the catalog.
    pub fn with_catalog<T>(
        &self,
        f: impl FnOnce(&mut Catalog) -> Result<T, PageError>,
    ) -> Result<T, PageError> {
        let mut cat = self.catalog.lock().map_err(|_| {
            PageError::internal("the catalog lock was poisoned by a failed request")
        })?;
        f(&mut cat)
    }

    /// The file `stored` (a catalogued episode path) resolves to, if it lies in the folder.
    pub fn episode_file(&self, stored: &str) -> Result<PathBuf, PageError> {
        confine(&self.episodes_dir, stored).map_err(|e| match e {
            FileRefusal::Outside(_) => PageError::forbidden(e.to_string()),
            FileRefusal::Missing(_) => PageError::not_found(e.to_string()),
        })
    }

    /// `read` of the episode file `stored` (a catalogued path), from `cache` while the file is
    /// unchanged.
    fn cached<T>(
        &self,
        cache: &Mutex<FileCache<T>>,
        stored: &str,
        read: impl FnOnce(&std::path::Path) -> Result<T, PageError>,
    ) -> Result<Arc<T>, PageError> {
        let path = self.episode_file(stored)?;
        let meta = std::fs::metadata(&path)
            .map_err(|e| PageError::not_found(format!("{}: {e}", path.display())))?;
        let stamp = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
        let len = meta.len();
        let poisoned = || PageError::internal("an episode cache was poisoned by a failed request");
        if let Some(v) = cache.lock().map_err(|_| poisoned())?.get(&path, stamp, len) {
            return Ok(v);
        }
        let v = Arc::new(read(&path)?);
        cache
            .lock()
            .map_err(|_| poisoned())?
            .put(path, stamp, len, v.clone());
        Ok(v)
    }

    /// The timeline of the episode whose catalogued file is `stored`.
    pub fn timeline(&self, stored: &str) -> Result<Arc<Timeline>, PageError> {
        self.cached(&self.timelines, stored, |path| {
            Timeline::read(path).map_err(|e| PageError::unprocessable(e.to_string()))
        })
    }

    /// The thumbnail of the episode whose catalogued file is `stored`: frame `index` of
    /// `camera`, as recorded (JPEG); `None` when that camera has no frames.
    pub fn thumbnail(
        &self,
        stored: &str,
        camera: &str,
        index: usize,
    ) -> Result<Arc<Option<Vec<u8>>>, PageError> {
        self.cached(&self.thumbnails, stored, |path| {
            Timeline::read_frame(path, camera, index)
                .map_err(|e| PageError::unprocessable(e.to_string()))
        })
    }
}
