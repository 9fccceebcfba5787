//! The API token: generated on first start, stored in the data directory with mode 0600.

use std::io::Read;
use std::path::Path;

/// Fills `buf` from the OS's random source.
pub fn random_bytes(buf: &mut [u8]) {
    let ok = std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(buf));
    if ok.is_err() {
        // No /dev/urandom: mix the clock and the process id (ids only, never the token).
        let mut x = crate::storage::now().to_bits() ^ u64::from(std::process::id());
        for b in buf.iter_mut() {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *b = (x >> 56) as u8;
        }
    }
}

/// The token in `<data>/token`, created (mode 0600) if missing. Returns it and whether it
/// was created now.
pub fn load_or_create(data_dir: &Path) -> std::io::Result<(String, bool)> {
    let path = data_dir.join("token");
    if let Ok(t) = std::fs::read_to_string(&path) {
        let t = t.trim().to_string();
        if !t.is_empty() {
            return Ok((t, false));
        }
    }
    let mut b = [0u8; 24];
    if std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .is_err()
    {
        return Err(std::io::Error::other(
            "no /dev/urandom to generate a token; pass --token",
        ));
    }
    let token: String = b.iter().map(|x| format!("{x:02x}")).collect();
    let tmp = data_dir.join(".token.tmp");
    {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)?;
        f.write_all(token.as_bytes())?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, &path)?;
    Ok((token, true))
}
