//! Storage of the few-shot object database: user objects are SQLite rows (name, phrases,
//! how many crops, their hash) with their 32 x 32 PNG crops in `<data>/objects/<name>/`;
//! built-in objects come from the code and their crops are rendered on first use into
//! `<data>/objects/.builtin-<version>/` (the version changes when the built-in set does).
//!
//! An add writes the crops into a temporary directory, renames it into place (which fails
//! if the name is taken) and only then inserts the row, so a failed or interrupted add
//! leaves no row and a row always has its files. Directories without a row (an add cut off
//! between the rename and the insert) are removed when the server starts.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use aviary_proto::objects::ObjectInfo;
use aviary_sim::object_database::builtin::{
    BUILTIN_IMAGES, builtin_landmarks, builtin_version, database_phrases, landmark_entry,
};
use aviary_sim::object_database::{ObjectDatabase, ObjectEntry};
use aviary_sim::render::Renderer;
use aviary_sim::world::landmarks::LandmarkDef;
use rusqlite::{OptionalExtension, params};

use super::db::{Store, StoreError, now};

/// Errors of the object store.
#[derive(Debug, thiserror::Error)]
pub enum ObjectError {
    /// The name is taken (by a built-in or a user object).
    #[error("an object called {0:?} already exists")]
    Exists(String),
    /// No such object.
    #[error("no object {0:?}")]
    NotFound(String),
    /// Built-in objects cannot be deleted.
    #[error("{0:?} is built in and cannot be deleted")]
    Builtin(String),
    /// The database failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Rendering the built-in crops failed.
    #[error("rendering built-in crops: {0}")]
    Render(String),
    /// A stored crop could not be read.
    #[error("{0}")]
    Corrupt(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ObjectError + '_ {
    move |source| ObjectError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// A user object's row.
#[derive(Debug, Clone, PartialEq)]
struct Row {
    name: String,
    phrases: Vec<String>,
    images: usize,
}

/// The object database's storage (see the module documentation).
pub struct ObjectStore {
    root: PathBuf,
    builtin_dir: PathBuf,
    builtin: Vec<&'static LandmarkDef>,
    /// Made on the first built-in render (creating a renderer costs ~0.1 s).
    renderer: Mutex<Option<Renderer>>,
}

/// The URL of crop `i` of object `name`.
pub fn image_url(name: &str, i: usize) -> String {
    format!("/v1/objects/{name}/images/{i}")
}

fn info(name: &str, phrases: Vec<String>, images: usize, builtin: bool) -> ObjectInfo {
    ObjectInfo {
        name: name.to_string(),
        phrases,
        images: (0..images).map(|i| image_url(name, i)).collect(),
        builtin,
    }
}

impl ObjectStore {
    /// The store under `root` (created if needed), with rows in `store`; removes what an
    /// interrupted add left behind.
    pub fn open(root: &Path, store: &Store) -> Result<Self, ObjectError> {
        std::fs::create_dir_all(root).map_err(io(root))?;
        let s = Self {
            root: root.to_path_buf(),
            builtin_dir: root.join(format!(".builtin-{}", builtin_version())),
            builtin: builtin_landmarks(),
            renderer: Mutex::new(None),
        };
        let rows: Vec<String> = s.rows(store)?.into_iter().map(|r| r.name).collect();
        for e in std::fs::read_dir(root).map_err(io(root))?.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let stale_tmp = name.starts_with(".tmp-");
            let stale_builtin = name.starts_with(".builtin-") && e.path() != s.builtin_dir;
            let orphan = !name.starts_with('.') && !rows.contains(&name);
            if stale_tmp || stale_builtin || orphan {
                tracing::info!("objects: removing {}", e.path().display());
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        Ok(s)
    }

    fn builtin_def(&self, name: &str) -> Option<&'static LandmarkDef> {
        self.builtin.iter().copied().find(|d| d.name == name)
    }

    fn rows(&self, store: &Store) -> Result<Vec<Row>, ObjectError> {
        Ok(store.with(|c| {
            let mut st = c.prepare("SELECT name, phrases, images FROM objects ORDER BY name")?;
            let rows = st
                .query_map([], |r| {
                    Ok((
                        r.get::<_, String>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, i64>(2)?,
                    ))
                })?
                .collect::<Result<Vec<_>, _>>()?;
            rows.into_iter()
                .map(|(name, phrases, images)| {
                    let phrases = serde_json::from_str(&phrases)
                        .map_err(|e| StoreError::Corrupt(format!("object {name}: {e}")))?;
                    Ok(Row {
                        name,
                        phrases,
                        images: images.max(0) as usize,
                    })
                })
                .collect()
        })?)
    }

    fn row(&self, store: &Store, name: &str) -> Result<Option<Row>, ObjectError> {
        let found = store.with(|c| {
            Ok(c.query_row(
                "SELECT phrases, images FROM objects WHERE name = ?1",
                params![name],
                |r| Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?)),
            )
            .optional()?)
        })?;
        found
            .map(|(phrases, images)| {
                Ok(Row {
                    name: name.to_string(),
                    phrases: serde_json::from_str(&phrases).map_err(|e| {
                        ObjectError::Store(StoreError::Corrupt(format!("object {name}: {e}")))
                    })?,
                    images: images.max(0) as usize,
                })
            })
            .transpose()
    }

    /// Every object, built-in ones first, each group by name.
    pub fn list(&self, store: &Store) -> Result<Vec<ObjectInfo>, ObjectError> {
        let mut builtin: Vec<ObjectInfo> = self
            .builtin
            .iter()
            .map(|d| info(d.name, database_phrases(d), BUILTIN_IMAGES, true))
            .collect();
        builtin.sort_by(|a, b| a.name.cmp(&b.name));
        let user = self
            .rows(store)?
            .into_iter()
            .map(|r| info(&r.name, r.phrases, r.images, false));
        Ok(builtin.into_iter().chain(user).collect())
    }

    /// The object called `name`.
    pub fn get(&self, store: &Store, name: &str) -> Result<Option<ObjectInfo>, ObjectError> {
        if let Some(d) = self.builtin_def(name) {
            return Ok(Some(info(
                d.name,
                database_phrases(d),
                BUILTIN_IMAGES,
                true,
            )));
        }
        Ok(self
            .row(store, name)?
            .map(|r| info(&r.name, r.phrases, r.images, false)))
    }

    /// Stores a user object (see the module documentation for the order of writes).
    pub fn add(&self, store: &Store, entry: &ObjectEntry) -> Result<ObjectInfo, ObjectError> {
        let name = entry.name();
        if self.builtin_def(name).is_some() {
            return Err(ObjectError::Exists(name.to_string()));
        }
        let mut nonce = [0u8; 6];
        crate::token::random_bytes(&mut nonce);
        let tmp = self.root.join(format!(
            ".tmp-{name}-{}",
            nonce.iter().map(|b| format!("{b:02x}")).collect::<String>()
        ));
        let written = (|| {
            std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
            for (i, img) in entry.images().iter().enumerate() {
                let p = tmp.join(format!("{i}.png"));
                img.save(&p)
                    .map_err(|e| ObjectError::Corrupt(format!("{}: {e}", p.display())))?;
            }
            Ok::<(), ObjectError>(())
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
        let dest = self.root.join(name);
        if dest.exists() || std::fs::rename(&tmp, &dest).is_err() {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(if self.row(store, name)?.is_some() || dest.exists() {
                ObjectError::Exists(name.to_string())
            } else {
                ObjectError::Io {
                    path: dest.display().to_string(),
                    source: std::io::Error::other("could not move the crops into place"),
                }
            });
        }
        let phrases = serde_json::to_string(entry.phrases())
            .map_err(|e| ObjectError::Corrupt(e.to_string()))?;
        let inserted = store.with(|c| {
            Ok(c.execute(
                "INSERT OR IGNORE INTO objects (name, phrases, images, content_hash, created_at) \
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![
                    name,
                    phrases,
                    entry.images().len() as i64,
                    entry.content_hash(),
                    now()
                ],
            )?)
        });
        match inserted {
            Ok(1) => Ok(info(
                name,
                entry.phrases().to_vec(),
                entry.images().len(),
                false,
            )),
            other => {
                let _ = std::fs::remove_dir_all(&dest);
                match other {
                    Err(e) => Err(e.into()),
                    _ => Err(ObjectError::Exists(name.to_string())),
                }
            }
        }
    }

    /// Deletes a user object (its row first, then its crops).
    pub fn delete(&self, store: &Store, name: &str) -> Result<(), ObjectError> {
        if self.builtin_def(name).is_some() {
            return Err(ObjectError::Builtin(name.to_string()));
        }
        let n =
            store.with(|c| Ok(c.execute("DELETE FROM objects WHERE name = ?1", params![name])?))?;
        if n == 0 {
            return Err(ObjectError::NotFound(name.to_string()));
        }
        let _ = std::fs::remove_dir_all(self.root.join(name));
        Ok(())
    }

    /// The PNG file of crop `i` of `name`, rendering a built-in object's crops first if
    /// they are not cached (blocking: call off the async runtime). `Ok(None)` when there is
    /// no such object or crop.
    pub fn image_path(
        &self,
        store: &Store,
        name: &str,
        i: usize,
    ) -> Result<Option<PathBuf>, ObjectError> {
        if let Some(def) = self.builtin_def(name) {
            if i >= BUILTIN_IMAGES {
                return Ok(None);
            }
            self.ensure_builtin(def)?;
            return Ok(Some(self.builtin_dir.join(name).join(format!("{i}.png"))));
        }
        Ok(self
            .row(store, name)?
            .filter(|r| i < r.images)
            .map(|_| self.root.join(name).join(format!("{i}.png"))))
    }

    /// Renders and caches a built-in object's crops unless cached.
    fn ensure_builtin(&self, def: &LandmarkDef) -> Result<(), ObjectError> {
        let dir = self.builtin_dir.join(def.name);
        if dir.join(format!("{}.png", BUILTIN_IMAGES - 1)).exists() {
            return Ok(());
        }
        let mut guard = self
            .renderer
            .lock()
            .map_err(|_| ObjectError::Render("renderer lock poisoned".into()))?;
        if dir.exists() {
            // Another request rendered it while this one waited.
            return Ok(());
        }
        if guard.is_none() {
            *guard = Some(Renderer::new().map_err(|e| ObjectError::Render(e.to_string()))?);
        }
        let Some(renderer) = guard.as_mut() else {
            return Err(ObjectError::Render("no renderer".into()));
        };
        let entry =
            landmark_entry(renderer, def, true).map_err(|e| ObjectError::Render(e.to_string()))?;
        let tmp = self.builtin_dir.join(format!(".tmp-{}", def.name));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        for (i, img) in entry.images().iter().enumerate() {
            let p = tmp.join(format!("{i}.png"));
            img.save(&p)
                .map_err(|e| ObjectError::Corrupt(format!("{}: {e}", p.display())))?;
        }
        std::fs::rename(&tmp, &dir).map_err(io(&dir))?;
        Ok(())
    }

    /// The whole database as it is now (built-in crops rendered where missing; blocking),
    /// for a job to save into its directory and name by its snapshot id.
    pub fn snapshot(&self, store: &Store) -> Result<ObjectDatabase, ObjectError> {
        let mut db = ObjectDatabase::new();
        let load = |dir: &Path, n: usize| -> Result<Vec<image::RgbImage>, ObjectError> {
            (0..n)
                .map(|i| {
                    let p = dir.join(format!("{i}.png"));
                    image::open(&p)
                        .map(|img| img.to_rgb8())
                        .map_err(|e| ObjectError::Corrupt(format!("{}: {e}", p.display())))
                })
                .collect()
        };
        for def in &self.builtin {
            self.ensure_builtin(def)?;
            let images = load(&self.builtin_dir.join(def.name), BUILTIN_IMAGES)?;
            let e = ObjectEntry::new(def.name, &database_phrases(def), images, true)
                .map_err(|e| ObjectError::Corrupt(e.to_string()))?;
            db.insert(e)
                .map_err(|e| ObjectError::Corrupt(e.to_string()))?;
        }
        for r in self.rows(store)? {
            let images = load(&self.root.join(&r.name), r.images)?;
            let e = ObjectEntry::new(&r.name, &r.phrases, images, false)
                .map_err(|e| ObjectError::Corrupt(format!("object {}: {e}", r.name)))?;
            db.insert(e)
                .map_err(|e| ObjectError::Corrupt(e.to_string()))?;
        }
        Ok(db)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn entry(name: &str) -> ObjectEntry {
        let imgs = (0..5)
            .map(|i| image::RgbImage::from_pixel(32, 32, image::Rgb([i * 40, 9, 200])))
            .collect();
        let phrases: Vec<String> = (0..5).map(|i| format!("the {name} {i}")).collect();
        ObjectEntry::new(name, &phrases, imgs, false).unwrap()
    }

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aviary-objstore-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn adds_lists_and_deletes_without_leaving_files() {
        let d = tmp("crud");
        let store = Store::open(&d.join("db.sqlite")).unwrap();
        let objects = ObjectStore::open(&d.join("objects"), &store).unwrap();
        let n_builtin = objects.list(&store).unwrap().len();
        let added = objects.add(&store, &entry("stump-one")).unwrap();
        assert_eq!(added.images.len(), 5);
        assert!(!added.builtin);
        assert!(matches!(
            objects.add(&store, &entry("stump-one")),
            Err(ObjectError::Exists(_))
        ));
        assert!(matches!(
            objects.add(&store, &entry("planter")),
            Err(ObjectError::Exists(_))
        ));
        let list = objects.list(&store).unwrap();
        assert_eq!(list.len(), n_builtin + 1);
        assert_eq!(objects.get(&store, "stump-one").unwrap(), Some(added));
        let p = objects.image_path(&store, "stump-one", 4).unwrap().unwrap();
        assert!(p.exists());
        assert!(
            objects
                .image_path(&store, "stump-one", 5)
                .unwrap()
                .is_none()
        );
        assert!(matches!(
            objects.delete(&store, "planter"),
            Err(ObjectError::Builtin(_))
        ));
        objects.delete(&store, "stump-one").unwrap();
        assert!(!p.exists());
        assert!(matches!(
            objects.delete(&store, "stump-one"),
            Err(ObjectError::NotFound(_))
        ));
        // Only the (empty) store directory remains: no temporary or orphan directories.
        let left: Vec<_> = std::fs::read_dir(d.join("objects"))
            .unwrap()
            .flatten()
            .collect();
        assert!(left.is_empty(), "{left:?}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_orphaned_directory_is_removed_on_open_and_rows_survive_a_reopen() {
        let d = tmp("reopen");
        let store = Store::open(&d.join("db.sqlite")).unwrap();
        let objects = ObjectStore::open(&d.join("objects"), &store).unwrap();
        objects.add(&store, &entry("kept")).unwrap();
        std::fs::create_dir_all(d.join("objects/orphan")).unwrap();
        std::fs::create_dir_all(d.join("objects/.tmp-half-0000")).unwrap();
        drop(objects);
        let objects = ObjectStore::open(&d.join("objects"), &store).unwrap();
        assert!(!d.join("objects/orphan").exists());
        assert!(!d.join("objects/.tmp-half-0000").exists());
        assert!(objects.get(&store, "kept").unwrap().is_some());
        assert!(
            objects
                .image_path(&store, "kept", 0)
                .unwrap()
                .unwrap()
                .exists()
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
