//! Writing a file so that readers see either the old content or the whole new one, never a
//! part: write a temporary file beside it, then rename it into place.

use std::path::Path;

/// Writes `bytes` to `path` atomically (temporary file in the same directory, then rename).
/// The error names the file that failed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let named = |p: &Path| {
        let p = p.display().to_string();
        move |e: std::io::Error| std::io::Error::new(e.kind(), format!("{p}: {e}"))
    };
    std::fs::write(&tmp, bytes).map_err(named(&tmp))?;
    std::fs::rename(&tmp, path).map_err(named(path))
}

#[cfg(test)]
mod tests {
    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("aviary-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok();
        let p = dir.join("a.json");
        super::write_atomic(&p, b"one").ok();
        super::write_atomic(&p, b"two").ok();
        assert_eq!(std::fs::read(&p).ok().as_deref(), Some(&b"two"[..]));
        let left = std::fs::read_dir(&dir).map_or(0, |d| d.count());
        assert_eq!(left, 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
