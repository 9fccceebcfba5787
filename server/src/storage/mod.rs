//! Persistence: the SQLite job database; checkpoints and logs are files in each job's
//! directory beside it.

pub mod atomic;
pub mod db;

pub use atomic::write_atomic;
pub use db::{Store, StoreError, StoredEvent, now};
