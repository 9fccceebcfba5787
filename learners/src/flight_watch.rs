//! What the watcher of a live flight (the server's `/v1/flights`, either task) answers after
//! each decision: fly on, or end the flight where it is.

/// What a watcher wants after a decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watch {
    /// Fly on.
    Continue,
    /// End the flight here (the drone stops where it is; the flight counts as cancelled).
    Stop,
}
