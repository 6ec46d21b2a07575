//! Replacing a catalog's contents with another catalog file's, as one transaction: how `catalog
//! rebuild --replace` swaps in a catalog it built beside the old one. Other processes see the old
//! contents or the new, never a mix and never an empty catalog; their writes queue behind the swap
//! (busy timeout) and land after it. The database file keeps its name and inode, so a process that
//! has it open keeps writing to the catalog everyone reads.

use std::path::Path;

use crate::backend::{Conn, Db};
use crate::migration;
use crate::{Catalog, CatalogError, Result};

impl Catalog {
    fn sqlite(&self, what: &'static str) -> Result<&rusqlite::Connection> {
        match self.conn() {
            Conn::Sqlite(c) => Ok(c),
            Conn::Postgres(_) => Err(CatalogError::Unsupported {
                what,
                location: self.location().to_string(),
            }),
        }
    }

    /// A consistent copy of the whole catalog written to `dest` (which must not exist), taken in
    /// one read transaction (`VACUUM INTO`), so concurrent writers do not tear it.
    pub fn backup_into(&self, dest: &Path) -> Result<()> {
        if dest.exists() {
            return Err(CatalogError::io(
                dest,
                std::io::Error::from(std::io::ErrorKind::AlreadyExists),
            ));
        }
        let text = dest
            .to_str()
            .ok_or_else(|| CatalogError::io(dest, std::io::Error::other("path is not UTF-8")))?;
        self.sqlite("backing up the catalog")?
            .execute("VACUUM INTO ?1", [text])?;
        Ok(())
    }

    /// Replaces every table's rows with those of the fowm catalog at `fresh` (same schema
    /// version), in one `IMMEDIATE` transaction. On any error nothing changes.
    pub fn replace_contents(&mut self, fresh: &Path) -> Result<()> {
        let text = fresh
            .to_str()
            .ok_or_else(|| CatalogError::io(fresh, std::io::Error::other("path is not UTF-8")))?;
        let conn = self.sqlite("replacing the catalog's contents")?;
        conn.execute("ATTACH DATABASE ?1 AS fresh", [text])?;
        let out = self.swap_in_attached(fresh);
        let detached = self
            .sqlite("replacing the catalog's contents")?
            .execute("DETACH DATABASE fresh", []);
        out?;
        detached?;
        Ok(())
    }

    fn swap_in_attached(&mut self, fresh: &Path) -> Result<()> {
        let theirs: u32 = self.conn().scalar("PRAGMA fresh.user_version", &[])?;
        let ours = migration::version(self.conn())?;
        if theirs != ours {
            return Err(CatalogError::Migration {
                path: fresh.to_path_buf(),
                from: theirs,
                to: ours,
                source: Box::new(CatalogError::Value(format!(
                    "the fresh catalog has schema version {theirs}, this one {ours}"
                ))),
            });
        }
        let tables: Vec<String> = self.conn().column(
            "SELECT name FROM main.sqlite_master WHERE type = 'table' \
             AND name NOT LIKE 'sqlite_%' ORDER BY name",
            &[],
        )?;
        self.write(|tx| {
            // Rows reference each other (tags → episodes); check the references once, at commit.
            tx.batch("PRAGMA defer_foreign_keys = ON")?;
            for t in &tables {
                tx.execute(&format!("DELETE FROM main.\"{t}\""), &[])?;
            }
            for t in &tables {
                let cols: Vec<String> = tx
                    .rows(&format!("PRAGMA main.table_info(\"{t}\")"), &[])?
                    .iter()
                    .map(|r| r.get::<String>(1))
                    .collect::<Result<_>>()?;
                let cols = cols
                    .iter()
                    .map(|c| format!("\"{c}\""))
                    .collect::<Vec<_>>()
                    .join(", ");
                tx.execute(
                    &format!("INSERT INTO main.\"{t}\" ({cols}) SELECT {cols} FROM fresh.\"{t}\""),
                    &[],
                )?;
            }
            Ok(())
        })
    }
}
