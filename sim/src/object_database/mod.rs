//! The object database of few-shot grounding (REFERENCE.md A): per object a few 32 x 32
//! image crops and a few referring phrases. Grounding aligns what the drone sees and what
//! the instruction names against it, so adding an entry extends grounding to a new object
//! without retraining.
//!
//! An entry is validated here once ([`ObjectEntry::new`]); the server's storage, the CLI and
//! the grounding models all take entries from this one constructor. A database is
//! identified by its [`ObjectDatabase::snapshot_id`], a hash of its contents, which jobs
//! record so a result names the exact database it was evaluated against.

pub mod builtin;
pub mod crops;

use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use aviary_proto::FieldError;

/// Side of every stored crop, pixels.
pub const CROP_SIZE: u32 = 32;
/// Fewest images an entry may have (drif's database uses five).
pub const MIN_IMAGES: usize = 5;
/// Most images an entry may have.
pub const MAX_IMAGES: usize = 64;
/// Fewest phrases an entry may have.
pub const MIN_PHRASES: usize = 5;
/// Most phrases an entry may have.
pub const MAX_PHRASES: usize = 64;
/// Longest phrase once normalised, characters.
pub const MAX_PHRASE_CHARS: usize = 80;
/// Longest name, bytes.
pub const MAX_NAME_BYTES: usize = 48;
/// Largest side of an uploaded image before it is cropped to [`CROP_SIZE`], pixels.
pub const MAX_IMAGE_SIDE: u32 = 4096;

/// Errors reading or writing a database directory.
#[derive(Debug, thiserror::Error)]
pub enum DatabaseError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The index or an image is malformed.
    #[error("{0}")]
    Format(String),
    /// An entry breaks a rule (the field named).
    #[error(transparent)]
    Field(#[from] FieldError),
}

/// One object: a name, its phrases and its crops.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectEntry {
    name: String,
    phrases: Vec<String>,
    images: Vec<image::RgbImage>,
    builtin: bool,
}

/// Checks an object name: 1-48 bytes of lower-case ASCII letters, digits and single
/// hyphens, starting with a letter (it names a directory and appears in URLs).
pub fn validate_name(name: &str) -> Result<(), FieldError> {
    let ok_chars = name
        .bytes()
        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-');
    if name.is_empty()
        || name.len() > MAX_NAME_BYTES
        || !ok_chars
        || !name.starts_with(|c: char| c.is_ascii_lowercase())
        || name.ends_with('-')
        || name.contains("--")
    {
        return Err(FieldError::new(
            "name",
            format!(
                "must be 1-{MAX_NAME_BYTES} lower-case letters, digits and single hyphens, \
                 starting with a letter, got {name:?}"
            ),
        ));
    }
    Ok(())
}

/// Normalises a phrase (trimmed, lower-case, single spaces) and checks it: 1 to
/// [`MAX_PHRASE_CHARS`] characters once normalised, no control characters. Normalising a
/// normalised phrase returns it unchanged.
pub fn normalise_phrase(index: usize, phrase: &str) -> Result<String, FieldError> {
    let p = phrase
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_lowercase();
    let n = p.chars().count();
    if n == 0 || n > MAX_PHRASE_CHARS {
        return Err(FieldError::new(
            format!("phrase[{index}]"),
            format!(
                "must be 1-{MAX_PHRASE_CHARS} characters of text once trimmed and lower-cased, \
                 got {n}"
            ),
        ));
    }
    if p.chars().any(|c| c.is_control()) {
        return Err(FieldError::new(
            format!("phrase[{index}]"),
            "must not contain control characters",
        ));
    }
    Ok(p)
}

/// Decodes an uploaded PNG or JPEG into a [`CROP_SIZE`] crop (resized as it is: the user's
/// image is taken to show the object filling it, like drif's database photos).
pub fn decode_image(index: usize, bytes: &[u8]) -> Result<image::RgbImage, FieldError> {
    let field = format!("image[{index}]");
    let format = image::guess_format(bytes)
        .ok()
        .filter(|f| matches!(f, image::ImageFormat::Png | image::ImageFormat::Jpeg))
        .ok_or_else(|| FieldError::new(field.clone(), "must be a PNG or JPEG file"))?;
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(256 << 20);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| FieldError::new(field.clone(), format!("cannot be decoded: {e}")))?;
    if img.width() < 4 || img.height() < 4 {
        return Err(FieldError::new(
            field,
            format!(
                "must be at least 4 x 4 pixels, got {} x {}",
                img.width(),
                img.height()
            ),
        ));
    }
    Ok(crops::resize_to_crop(&img.to_rgb8()))
}

impl ObjectEntry {
    /// An entry, validated: the name ([`validate_name`]), [`MIN_PHRASES`]-[`MAX_PHRASES`]
    /// distinct phrases (normalised) and [`MIN_IMAGES`]-[`MAX_IMAGES`] crops, each resized to
    /// [`CROP_SIZE`] if it is not already. Errors name the field (`name`, `phrase`,
    /// `phrase[i]`, `image`).
    pub fn new(
        name: &str,
        phrases: &[String],
        images: Vec<image::RgbImage>,
        builtin: bool,
    ) -> Result<Self, FieldError> {
        validate_name(name)?;
        if !(MIN_PHRASES..=MAX_PHRASES).contains(&phrases.len()) {
            return Err(FieldError::new(
                "phrase",
                format!(
                    "need {MIN_PHRASES}-{MAX_PHRASES} phrases, got {}",
                    phrases.len()
                ),
            ));
        }
        let mut normalised: Vec<String> = Vec::with_capacity(phrases.len());
        for (i, p) in phrases.iter().enumerate() {
            let p = normalise_phrase(i, p)?;
            if normalised.contains(&p) {
                return Err(FieldError::new(
                    format!("phrase[{i}]"),
                    format!("{p:?} is given twice"),
                ));
            }
            normalised.push(p);
        }
        if !(MIN_IMAGES..=MAX_IMAGES).contains(&images.len()) {
            return Err(FieldError::new(
                "image",
                format!(
                    "need {MIN_IMAGES}-{MAX_IMAGES} images, got {}",
                    images.len()
                ),
            ));
        }
        let images = images
            .into_iter()
            .map(|img| {
                if img.dimensions() == (CROP_SIZE, CROP_SIZE) {
                    img
                } else {
                    crops::resize_to_crop(&img)
                }
            })
            .collect();
        Ok(Self {
            name: name.to_string(),
            phrases: normalised,
            images,
            builtin,
        })
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its phrases (normalised: lower-case, single spaces).
    pub fn phrases(&self) -> &[String] {
        &self.phrases
    }

    /// Its crops, each [`CROP_SIZE`] square.
    pub fn images(&self) -> &[image::RgbImage] {
        &self.images
    }

    /// Whether it was rendered from the landmarks aviary ships (not added by a user).
    pub fn builtin(&self) -> bool {
        self.builtin
    }

    /// SHA-256 of its contents (name, phrases, pixels), hex.
    pub fn content_hash(&self) -> String {
        let mut h = Sha256::new();
        self.hash_into(&mut h);
        hex(&h.finalize())
    }

    fn hash_into(&self, h: &mut Sha256) {
        h.update((self.name.len() as u64).to_le_bytes());
        h.update(self.name.as_bytes());
        h.update((self.phrases.len() as u64).to_le_bytes());
        for p in &self.phrases {
            h.update((p.len() as u64).to_le_bytes());
            h.update(p.as_bytes());
        }
        h.update((self.images.len() as u64).to_le_bytes());
        for img in &self.images {
            h.update(img.as_raw());
        }
        h.update([u8::from(self.builtin)]);
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// One entry of a database directory's `objects.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EntryRecord {
    /// Object name (also its sub-directory).
    pub name: String,
    /// Its phrases.
    pub phrases: Vec<String>,
    /// Its crops, relative to the database directory.
    pub images: Vec<String>,
    /// Whether it is built in.
    pub builtin: bool,
}

/// A database directory's index (`objects.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatabaseIndex {
    /// [`ObjectDatabase::snapshot_id`] of the contents.
    pub snapshot: String,
    /// Entries, sorted by name.
    pub objects: Vec<EntryRecord>,
}

/// A set of objects, kept sorted by name (names are unique).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ObjectDatabase {
    entries: Vec<ObjectEntry>,
}

impl ObjectDatabase {
    /// An empty database.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an entry; a name already present is refused (field `name`).
    pub fn insert(&mut self, entry: ObjectEntry) -> Result<(), FieldError> {
        match self
            .entries
            .binary_search_by(|e| e.name.as_str().cmp(entry.name()))
        {
            Ok(_) => Err(FieldError::new(
                "name",
                format!("an object called {:?} already exists", entry.name),
            )),
            Err(at) => {
                self.entries.insert(at, entry);
                Ok(())
            }
        }
    }

    /// Removes and returns the entry called `name`.
    pub fn remove(&mut self, name: &str) -> Option<ObjectEntry> {
        let at = self
            .entries
            .binary_search_by(|e| e.name.as_str().cmp(name))
            .ok()?;
        Some(self.entries.remove(at))
    }

    /// The entry called `name`.
    pub fn get(&self, name: &str) -> Option<&ObjectEntry> {
        self.entries
            .binary_search_by(|e| e.name.as_str().cmp(name))
            .ok()
            .map(|i| &self.entries[i])
    }

    /// Entries, sorted by name.
    pub fn entries(&self) -> &[ObjectEntry] {
        &self.entries
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether it has no entries.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// SHA-256 over every entry in name order, hex: equal contents, equal id.
    pub fn snapshot_id(&self) -> String {
        let mut h = Sha256::new();
        h.update((self.entries.len() as u64).to_le_bytes());
        for e in &self.entries {
            e.hash_into(&mut h);
        }
        hex(&h.finalize())
    }

    /// Writes the database to `dir` (`objects.json` and `<name>/<i>.png`), replacing the
    /// index last and atomically, so a reader sees the old or the new database whole.
    pub fn save(&self, dir: &Path) -> Result<DatabaseIndex, DatabaseError> {
        let io = |path: &Path| {
            let path = path.display().to_string();
            move |source| DatabaseError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let mut objects = Vec::with_capacity(self.entries.len());
        for e in &self.entries {
            let sub = dir.join(&e.name);
            std::fs::create_dir_all(&sub).map_err(io(&sub))?;
            let mut images = Vec::with_capacity(e.images.len());
            for (i, img) in e.images.iter().enumerate() {
                let rel = format!("{}/{i}.png", e.name);
                let path = dir.join(&rel);
                img.save(&path)
                    .map_err(|err| DatabaseError::Format(format!("{}: {err}", path.display())))?;
                images.push(rel);
            }
            objects.push(EntryRecord {
                name: e.name.clone(),
                phrases: e.phrases.clone(),
                images,
                builtin: e.builtin,
            });
        }
        let index = DatabaseIndex {
            snapshot: self.snapshot_id(),
            objects,
        };
        let json =
            serde_json::to_vec_pretty(&index).map_err(|e| DatabaseError::Format(e.to_string()))?;
        let tmp = dir.join(".objects.json.tmp");
        std::fs::write(&tmp, json).map_err(io(&tmp))?;
        let path = dir.join("objects.json");
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
        Ok(index)
    }

    /// Reads a database written by [`ObjectDatabase::save`], checking every entry again and
    /// the snapshot id against the contents.
    pub fn load(dir: &Path) -> Result<Self, DatabaseError> {
        let path = dir.join("objects.json");
        let bytes = std::fs::read(&path).map_err(|source| DatabaseError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let index: DatabaseIndex = serde_json::from_slice(&bytes)
            .map_err(|e| DatabaseError::Format(format!("{}: {e}", path.display())))?;
        let mut db = Self::new();
        for rec in &index.objects {
            let mut images = Vec::with_capacity(rec.images.len());
            for rel in &rec.images {
                if rel.starts_with('/') || rel.split('/').any(|c| c == "..") {
                    return Err(DatabaseError::Format(format!(
                        "{}: image path {rel:?} leaves the database",
                        path.display()
                    )));
                }
                let p = dir.join(rel);
                let img = image::open(&p)
                    .map_err(|e| DatabaseError::Format(format!("{}: {e}", p.display())))?;
                images.push(img.to_rgb8());
            }
            db.insert(ObjectEntry::new(
                &rec.name,
                &rec.phrases,
                images,
                rec.builtin,
            )?)?;
        }
        let id = db.snapshot_id();
        if id != index.snapshot {
            return Err(DatabaseError::Format(format!(
                "{}: snapshot {} does not match its contents ({id})",
                path.display(),
                index.snapshot
            )));
        }
        Ok(db)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crop(v: u8) -> image::RgbImage {
        image::RgbImage::from_pixel(CROP_SIZE, CROP_SIZE, image::Rgb([v, 255 - v, 7]))
    }

    fn phrases(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("the thing {i}")).collect()
    }

    fn entry(name: &str) -> ObjectEntry {
        let imgs = (0..5).map(|i| crop(10 * i)).collect();
        ObjectEntry::new(name, &phrases(5), imgs, false).expect("valid entry")
    }

    #[test]
    fn entries_are_validated_naming_the_field() {
        let imgs = || (0..5).map(|i| crop(i as u8)).collect::<Vec<_>>();
        let field = |r: Result<ObjectEntry, FieldError>| r.err().map(|e| e.field);
        for bad in [
            "",
            "Tomb",
            "tomb stone",
            "-tomb",
            "tomb-",
            "to--mb",
            "9lives",
        ] {
            assert_eq!(
                field(ObjectEntry::new(bad, &phrases(5), imgs(), false)),
                Some("name".into()),
                "{bad:?}"
            );
        }
        assert_eq!(
            field(ObjectEntry::new("tomb", &phrases(4), imgs(), false)),
            Some("phrase".into())
        );
        let mut twice = phrases(5);
        twice[3] = "The  Thing 0".into();
        assert_eq!(
            field(ObjectEntry::new("tomb", &twice, imgs(), false)),
            Some("phrase[3]".into())
        );
        let mut empty = phrases(5);
        empty[1] = "   ".into();
        assert_eq!(
            field(ObjectEntry::new("tomb", &empty, imgs(), false)),
            Some("phrase[1]".into())
        );
        assert_eq!(
            field(ObjectEntry::new(
                "tomb",
                &phrases(5),
                imgs()[..4].to_vec(),
                false
            )),
            Some("image".into())
        );
        // Any size is resized to the crop size.
        let mut big = imgs();
        big[0] = image::RgbImage::new(90, 40);
        let e = ObjectEntry::new("tomb", &phrases(5), big, false).expect("valid");
        assert!(
            e.images()
                .iter()
                .all(|i| i.dimensions() == (CROP_SIZE, CROP_SIZE))
        );
        assert_eq!(e.phrases()[0], "the thing 0");
    }

    #[test]
    fn uploads_must_decode() {
        let mut png = Vec::new();
        crop(3)
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .expect("encode");
        assert_eq!(decode_image(0, &png).map(|i| i.dimensions()), Ok((32, 32)));
        assert_eq!(
            decode_image(2, b"GIF89a....").err().map(|e| e.field),
            Some("image[2]".into())
        );
        let truncated = &png[..png.len() / 2];
        assert_eq!(
            decode_image(1, truncated).err().map(|e| e.field),
            Some("image[1]".into())
        );
    }

    #[test]
    fn snapshots_identify_contents_and_survive_a_round_trip() {
        let mut db = ObjectDatabase::new();
        db.insert(entry("tomb")).expect("insert");
        db.insert(entry("boat")).expect("insert");
        assert_eq!(
            db.insert(entry("tomb")).err().map(|e| e.field),
            Some("name".into())
        );
        assert_eq!(
            db.entries().iter().map(|e| e.name()).collect::<Vec<_>>(),
            ["boat", "tomb"]
        );
        let id = db.snapshot_id();
        let dir = std::env::temp_dir().join(format!("aviary-objdb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let index = db.save(&dir).expect("save");
        assert_eq!(index.snapshot, id);
        let back = ObjectDatabase::load(&dir).expect("load");
        assert_eq!(back, db);
        assert_eq!(back.snapshot_id(), id);
        db.remove("boat");
        assert_ne!(db.snapshot_id(), id);
        // A tampered index is refused, not silently used.
        let p = dir.join("objects.json");
        let text = std::fs::read_to_string(&p).expect("index");
        std::fs::write(&p, text.replace("the thing 4", "the thing 9")).expect("write");
        assert!(ObjectDatabase::load(&dir).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
