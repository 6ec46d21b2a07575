//! What every request handler shares: the catalog (one connection behind a lock, used from
//! blocking threads), the episode folder, the access rules, and a small cache of episode
//! timelines so that dragging a slider does not read the file again for every frame.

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

/// A cached timeline: its file, that file's modification time and length when read, and it.
type CachedTimeline = (PathBuf, SystemTime, u64, Arc<Timeline>);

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
    timelines: Mutex<Vec<CachedTimeline>>,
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
            timelines: Mutex::new(Vec::new()),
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

    /// The timeline of the episode whose catalogued file is `stored`.
    pub fn timeline(&self, stored: &str) -> Result<Arc<Timeline>, PageError> {
        let path = self.episode_file(stored)?;
        let meta = std::fs::metadata(&path)
            .map_err(|e| PageError::not_found(format!("{}: {e}", path.display())))?;
        let stamp = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
        let len = meta.len();
        {
            let cache = self
                .timelines
                .lock()
                .map_err(|_| PageError::internal("timeline cache poisoned"))?;
            if let Some((_, _, _, t)) = cache
                .iter()
                .find(|(p, s, l, _)| *p == path && *s == stamp && *l == len)
            {
                return Ok(t.clone());
            }
        }
        let t =
            Arc::new(Timeline::read(&path).map_err(|e| PageError::unprocessable(e.to_string()))?);
        let mut cache = self
            .timelines
            .lock()
            .map_err(|_| PageError::internal("timeline cache poisoned"))?;
        cache.retain(|(p, _, _, _)| *p != path);
        cache.insert(0, (path, stamp, len, t.clone()));
        cache.truncate(CACHED_TIMELINES);
        Ok(t)
    }
}
