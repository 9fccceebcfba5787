//! A durable, append-only log of the sample batches a learner consumed, so a run killed at
//! any point resumes with exactly the data it had (SuReAL's grown dataset, for one).
//!
//! File layout: the 8-byte magic `AVJRNL01`, then one record per batch: body length (u64
//! little-endian), body, SHA-256 of the body. Body: round (u64), weights version (u64), then
//! worker name, header and payload, each as a u64 length and its bytes. Every append is
//! flushed to disk before it returns. A kill during an append leaves a torn last record,
//! which [`SampleJournal::open`] cuts off; a bad record anywhere before the end is corruption
//! and an error, and the file is left as it is.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::RuntimeError;
use super::samples::SampleBatch;

const MAGIC: &[u8; 8] = b"AVJRNL01";
const DIGEST: usize = 32;

/// An open journal, positioned for appending.
#[derive(Debug)]
pub struct SampleJournal {
    path: PathBuf,
    file: File,
    /// File offset just past each record.
    ends: Vec<u64>,
}

fn err(path: &Path, problem: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Journal {
        path: path.display().to_string(),
        problem: problem.to_string(),
    }
}

fn encode(batch: &SampleBatch) -> Vec<u8> {
    let mut body = Vec::with_capacity(48 + batch.header.len() + batch.payload.len());
    body.extend_from_slice(&batch.round.to_le_bytes());
    body.extend_from_slice(&batch.weights_version.to_le_bytes());
    for part in [batch.worker.as_bytes(), &batch.header, &batch.payload] {
        body.extend_from_slice(&(part.len() as u64).to_le_bytes());
        body.extend_from_slice(part);
    }
    body
}

/// Reads a little-endian u64 at `*at`, advancing it.
fn take_u64(body: &[u8], at: &mut usize) -> Option<u64> {
    let b = body.get(*at..*at + 8)?;
    *at += 8;
    Some(u64::from_le_bytes(b.try_into().ok()?))
}

fn take_bytes<'a>(body: &'a [u8], at: &mut usize) -> Option<&'a [u8]> {
    let len = usize::try_from(take_u64(body, at)?).ok()?;
    let b = body.get(*at..at.checked_add(len)?)?;
    *at += len;
    Some(b)
}

fn decode(body: &[u8]) -> Option<SampleBatch> {
    let mut at = 0;
    let round = take_u64(body, &mut at)?;
    let weights_version = take_u64(body, &mut at)?;
    let worker = String::from_utf8(take_bytes(body, &mut at)?.to_vec()).ok()?;
    let header = take_bytes(body, &mut at)?.to_vec();
    let payload = take_bytes(body, &mut at)?.to_vec();
    (at == body.len()).then_some(SampleBatch {
        worker,
        round,
        weights_version,
        header,
        payload,
    })
}

impl SampleJournal {
    /// Opens (or creates) the journal at `path` and returns it with every batch it holds,
    /// oldest first. A torn last record (a kill during its append) is removed from the file.
    pub fn open(path: &Path) -> Result<(Self, Vec<SampleBatch>), RuntimeError> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| err(path, e))?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(|e| err(path, e))?;
        if bytes.is_empty() {
            file.write_all(MAGIC).map_err(|e| err(path, e))?;
            file.sync_data().map_err(|e| err(path, e))?;
            let j = Self {
                path: path.to_path_buf(),
                file,
                ends: Vec::new(),
            };
            return Ok((j, Vec::new()));
        }
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(err(path, "not a sample journal (bad magic)"));
        }
        let mut batches = Vec::new();
        let mut ends = Vec::new();
        let mut at = MAGIC.len();
        let mut good_end = at;
        while at < bytes.len() {
            let start = at;
            let corrupt = |reason: &str, record: usize| {
                err(path, format!("record {record} at byte {start}: {reason}"))
            };
            let Some(len) = take_u64(&bytes, &mut at).and_then(|l| usize::try_from(l).ok()) else {
                break; // torn length
            };
            let Some(end) = at
                .checked_add(len)
                .and_then(|e| e.checked_add(DIGEST))
                .filter(|&e| e <= bytes.len())
            else {
                break; // torn body or digest
            };
            let body = &bytes[at..at + len];
            let digest = &bytes[at + len..end];
            if Sha256::digest(body).as_slice() != digest {
                if end == bytes.len() {
                    break; // the last record, half written
                }
                return Err(corrupt("checksum mismatch", batches.len()));
            }
            let Some(batch) = decode(body) else {
                return Err(corrupt("malformed body", batches.len()));
            };
            batches.push(batch);
            ends.push(end as u64);
            at = end;
            good_end = end;
        }
        if good_end < bytes.len() {
            file.set_len(good_end as u64).map_err(|e| err(path, e))?;
            file.sync_data().map_err(|e| err(path, e))?;
        }
        file.seek(SeekFrom::Start(good_end as u64))
            .map_err(|e| err(path, e))?;
        let j = Self {
            path: path.to_path_buf(),
            file,
            ends,
        };
        Ok((j, batches))
    }

    /// Appends `batch` and flushes it to disk.
    pub fn append(&mut self, batch: &SampleBatch) -> Result<(), RuntimeError> {
        let body = encode(batch);
        let mut record = Vec::with_capacity(8 + body.len() + DIGEST);
        record.extend_from_slice(&(body.len() as u64).to_le_bytes());
        record.extend_from_slice(&body);
        record.extend_from_slice(&Sha256::digest(&body));
        self.file
            .write_all(&record)
            .map_err(|e| err(&self.path, e))?;
        self.file.sync_data().map_err(|e| err(&self.path, e))?;
        let end = self.ends.last().copied().unwrap_or(MAGIC.len() as u64) + record.len() as u64;
        self.ends.push(end);
        Ok(())
    }

    /// Keeps only the first `n` batches (a learner resuming from a state older than the
    /// journal's end drops what it will produce again); durable when it returns.
    pub fn truncate(&mut self, n: usize) -> Result<(), RuntimeError> {
        if n >= self.ends.len() {
            return Ok(());
        }
        let end = match n {
            0 => MAGIC.len() as u64,
            n => self.ends[n - 1],
        };
        self.file.set_len(end).map_err(|e| err(&self.path, e))?;
        self.file.sync_data().map_err(|e| err(&self.path, e))?;
        self.file
            .seek(SeekFrom::Start(end))
            .map_err(|e| err(&self.path, e))?;
        self.ends.truncate(n);
        Ok(())
    }

    /// Batches in the journal.
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    /// Whether the journal holds no batch.
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// The journal's file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(round: u64, size: usize) -> SampleBatch {
        SampleBatch {
            worker: format!("w{}", round % 2),
            round,
            weights_version: round / 2,
            header: format!("{{\"round\":{round}}}").into_bytes(),
            payload: (0..size).map(|i| (i as u64 * 31 + round) as u8).collect(),
        }
    }

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("aviary-journal-{name}-{}", std::process::id()))
    }

    /// Truncating keeps the first batches, and appending after it continues from there; the
    /// file reopens with exactly what was kept plus what was appended.
    #[test]
    fn truncation_keeps_the_first_batches() -> Result<(), RuntimeError> {
        let path = temp("truncate");
        let _ = std::fs::remove_file(&path);
        let (mut j, _) = SampleJournal::open(&path)?;
        for r in 0..4 {
            j.append(&batch(r, 300 + r as usize))?;
        }
        j.truncate(2)?;
        assert_eq!(j.len(), 2);
        j.append(&batch(9, 10))?;
        drop(j);
        let (mut j, got) = SampleJournal::open(&path)?;
        assert_eq!(got, vec![batch(0, 300), batch(1, 301), batch(9, 10)]);
        j.truncate(0)?;
        drop(j);
        let (_, got) = SampleJournal::open(&path)?;
        assert!(got.is_empty());
        let _ = std::fs::remove_file(&path);
        Ok(())
    }

    /// After a kill in the middle of an append (the file ends in part of a record), the
    /// journal reopens with every complete batch, drops the torn one, and appends after them.
    #[test]
    fn resumes_after_a_kill_mid_append() -> Result<(), RuntimeError> {
        let path = temp("kill");
        let _ = std::fs::remove_file(&path);
        let written: Vec<SampleBatch> = (0..3).map(|r| batch(r, 1000 + r as usize)).collect();
        {
            let (mut j, old) = SampleJournal::open(&path)?;
            assert!(old.is_empty());
            for b in &written {
                j.append(b)?;
            }
        }
        let complete = std::fs::metadata(&path).map_err(|e| err(&path, e))?.len();
        // What a kill leaves: the 4th record's length, body and half its digest.
        let body = encode(&batch(3, 500));
        let mut torn = (body.len() as u64).to_le_bytes().to_vec();
        torn.extend_from_slice(&body);
        torn.extend_from_slice(&Sha256::digest(&body)[..16]);
        for cut in [3, 8 + 100, torn.len()] {
            let mut f = OpenOptions::new()
                .append(true)
                .open(&path)
                .map_err(|e| err(&path, e))?;
            f.write_all(&torn[..cut]).map_err(|e| err(&path, e))?;
            drop(f);
            let (j, got) = SampleJournal::open(&path)?;
            assert_eq!(got, written, "cut at {cut}");
            assert_eq!(j.len(), 3);
            let len = std::fs::metadata(&path).map_err(|e| err(&path, e))?.len();
            assert_eq!(len, complete, "the torn record is removed");
        }
        {
            let (mut j, _) = SampleJournal::open(&path)?;
            j.append(&batch(3, 10))?;
        }
        let (_, got) = SampleJournal::open(&path)?;
        assert_eq!(got.len(), 4);
        assert_eq!(got[3], batch(3, 10));
        let _ = std::fs::remove_file(&path);
        Ok(())
    }

    /// A damaged record before the last is corruption: an error, and the file is untouched.
    #[test]
    fn a_corrupt_record_in_the_middle_is_an_error() -> Result<(), RuntimeError> {
        let path = temp("corrupt");
        let _ = std::fs::remove_file(&path);
        {
            let (mut j, _) = SampleJournal::open(&path)?;
            for r in 0..3 {
                j.append(&batch(r, 200))?;
            }
        }
        let mut bytes = std::fs::read(&path).map_err(|e| err(&path, e))?;
        bytes[MAGIC.len() + 8 + 20] ^= 0xff;
        std::fs::write(&path, &bytes).map_err(|e| err(&path, e))?;
        let r = SampleJournal::open(&path);
        assert!(
            matches!(&r, Err(RuntimeError::Journal { problem, .. }) if problem.contains("record 0")),
            "{r:?}"
        );
        assert_eq!(std::fs::read(&path).map_err(|e| err(&path, e))?, bytes);
        std::fs::write(&path, b"something else").map_err(|e| err(&path, e))?;
        assert!(SampleJournal::open(&path).is_err());
        let _ = std::fs::remove_file(&path);
        Ok(())
    }

    /// Environment variable that makes [`child_appends_until_killed`] run (with the journal
    /// path as its value); unset, that test returns at once.
    const CHILD_ENV: &str = "AVIARY_JOURNAL_KILL_CHILD";

    /// The child half of [`resumes_after_the_process_is_killed`]: appends numbered batches of
    /// varying sizes until it is killed.
    #[test]
    fn child_appends_until_killed() -> Result<(), RuntimeError> {
        let Some(path) = std::env::var_os(CHILD_ENV) else {
            return Ok(());
        };
        let (mut j, old) = SampleJournal::open(Path::new(&path))?;
        let mut round = old.len() as u64;
        loop {
            j.append(&batch(round, 20_000 + (round as usize * 7919) % 50_000))?;
            round += 1;
        }
    }

    /// Runs this test binary's [`child_appends_until_killed`] in a child process, kills it
    /// with SIGKILL while it appends, and reopens the journal: every batch before the last
    /// complete one is there, in order and intact, and appending continues after them.
    #[test]
    fn resumes_after_the_process_is_killed() -> Result<(), Box<dyn std::error::Error>> {
        let path = temp("sigkill");
        let _ = std::fs::remove_file(&path);
        let exe = std::env::current_exe()?;
        let mut child = std::process::Command::new(exe)
            .args([
                "--exact",
                "runtime::journal::tests::child_appends_until_killed",
            ])
            .env(CHILD_ENV, &path)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()?;
        let started = std::time::Instant::now();
        while std::fs::metadata(&path).map_or(0, |m| m.len()) < 2_000_000 {
            if started.elapsed() > std::time::Duration::from_secs(60) {
                let _ = child.kill();
                return Err("the child wrote under 2 MB in 60 s".into());
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        child.kill()?;
        child.wait()?;
        let (mut j, got) = SampleJournal::open(&path)?;
        assert!(got.len() >= 10, "{} batches", got.len());
        for (i, b) in got.iter().enumerate() {
            assert_eq!(
                *b,
                batch(i as u64, 20_000 + (i * 7919) % 50_000),
                "batch {i}"
            );
        }
        j.append(&batch(got.len() as u64, 5))?;
        drop(j);
        let (_, again) = SampleJournal::open(&path)?;
        assert_eq!(again.len(), got.len() + 1);
        let _ = std::fs::remove_file(&path);
        Ok(())
    }
}
