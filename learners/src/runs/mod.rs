//! Whole staged runs that combine a task with the methods above it: PVN2's run
//! ([`pvn2`]: oracle data, Stage 1, Stage 2 by behaviour cloning, DAgger or SuReAL, the
//! evaluation) stands here because SuReAL stands on PVN2. A task whose run needs no method
//! above it keeps its run in its own folder (`orchard::pipeline`).

pub mod pvn2;
