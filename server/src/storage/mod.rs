//! Persistence: the SQLite database (jobs, their events, the object database's user
//! objects); checkpoints, logs and object crops are files beside it.

pub mod atomic;
pub mod db;
pub mod objects;

pub use atomic::write_atomic;
pub use db::{Store, StoreError, StoredEvent, now};
pub use objects::{ObjectError, ObjectStore};
