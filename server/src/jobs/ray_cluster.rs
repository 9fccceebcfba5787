//! The Ray cluster a server submits jobs to, through the Ray Jobs REST API of its dashboard:
//! submit, status, stop and log tail of one Ray job. [`super::ray_executor`] runs aviary jobs
//! on it.

use super::job_error::JobError;

/// The Ray cluster a server submits to (`aviary serve --ray-address`).
#[derive(Debug, Clone)]
pub struct RayCluster {
    /// `host:port` of the Ray dashboard (the Jobs API).
    pub dashboard: String,
    /// Bearer token for the Jobs API, where the cluster requires one.
    pub token: Option<String>,
    /// The URL drivers on the cluster reach this server at.
    pub callback_url: String,
    /// The Python interpreter of the entrypoint on the cluster (`python` by default).
    pub python: String,
    /// The token drivers report back with (this server's API token; it reaches the driver
    /// in its environment, never on its command line).
    pub server_token: String,
}

/// Errors talking to the Ray Jobs API.
#[derive(Debug, thiserror::Error)]
pub enum RayError {
    /// The address is not `http://host:port`.
    #[error("--ray-address {0:?}: expected http://host:port (the Ray dashboard)")]
    Address(String),
    /// The dashboard could not be reached.
    #[error("Ray Jobs API at {addr}: {source}")]
    Unreachable {
        /// `host:port`.
        addr: String,
        /// The connection error.
        source: std::io::Error,
    },
    /// The dashboard answered with an error.
    #[error("Ray Jobs API {method} {path}: HTTP {status}: {body}")]
    Status {
        /// Request method.
        method: String,
        /// Request path.
        path: String,
        /// HTTP status.
        status: u16,
        /// The answer (truncated).
        body: String,
    },
}

impl From<RayError> for JobError {
    fn from(e: RayError) -> Self {
        JobError::Failed(e.to_string())
    }
}

/// `host:port` of an `http://host:port[/]` address.
pub fn dashboard_of(url: &str) -> Result<String, RayError> {
    let rest = url
        .strip_prefix("http://")
        .ok_or_else(|| RayError::Address(url.to_string()))?;
    let hostport = rest.trim_end_matches('/');
    let valid = !hostport.is_empty()
        && !hostport.contains('/')
        && hostport
            .rsplit_once(':')
            .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok());
    if valid {
        Ok(hostport.to_string())
    } else {
        Err(RayError::Address(url.to_string()))
    }
}

/// A Ray job's status (`PENDING`, `RUNNING`, `STOPPED`, `SUCCEEDED`, `FAILED`) and message.
#[derive(Debug, Clone, PartialEq)]
pub struct RayStatus {
    /// The status word.
    pub status: String,
    /// Ray's message about it.
    pub message: String,
}

impl RayStatus {
    /// Whether the Ray job has ended.
    pub fn is_terminal(&self) -> bool {
        matches!(self.status.as_str(), "STOPPED" | "SUCCEEDED" | "FAILED")
    }
}

impl RayCluster {
    fn call(
        &self,
        method: &str,
        path: &str,
        body: Option<&serde_json::Value>,
    ) -> Result<crate::client::Response, RayError> {
        let bytes = body.map(|b| b.to_string().into_bytes());
        crate::client::request(
            &self.dashboard,
            method,
            path,
            self.token.as_deref(),
            &[],
            bytes.as_deref(),
        )
        .map_err(|source| RayError::Unreachable {
            addr: self.dashboard.clone(),
            source,
        })
    }

    fn fail(method: &str, path: &str, r: &crate::client::Response) -> RayError {
        let text = String::from_utf8_lossy(&r.body);
        RayError::Status {
            method: method.into(),
            path: path.into(),
            status: r.status,
            body: text.chars().take(500).collect(),
        }
    }

    /// The status of Ray job `id`; `None` when Ray has no such job.
    pub fn status(&self, id: &str) -> Result<Option<RayStatus>, RayError> {
        let path = format!("/api/jobs/{id}");
        let r = self.call("GET", &path, None)?;
        match r.status {
            404 => Ok(None),
            200 => {
                let v = r.json();
                Ok(Some(RayStatus {
                    status: v["status"].as_str().unwrap_or("UNKNOWN").to_string(),
                    message: v["message"].as_str().unwrap_or("").to_string(),
                }))
            }
            _ => Err(Self::fail("GET", &path, &r)),
        }
    }

    /// Submits the driver of aviary job `id` as Ray job `id`.
    pub fn submit(&self, id: &str) -> Result<(), RayError> {
        let entrypoint = format!(
            "{} -m aviary.ray_driver --server {} --job {id}",
            self.python, self.callback_url
        );
        let body = serde_json::json!({
            "entrypoint": entrypoint,
            "submission_id": id,
            // The token reaches the driver through its environment, not its command line.
            "runtime_env": {"env_vars": {"AVIARY_TOKEN": self.server_token}},
            "metadata": {"aviary_job": id},
        });
        let r = self.call("POST", "/api/jobs/", Some(&body))?;
        if r.status == 200 {
            Ok(())
        } else {
            Err(Self::fail("POST", "/api/jobs/", &r))
        }
    }

    /// Asks Ray to stop job `id` (the driver and its actors).
    pub fn stop(&self, id: &str) -> Result<(), RayError> {
        let path = format!("/api/jobs/{id}/stop");
        let r = self.call("POST", &path, None)?;
        if r.status == 200 {
            Ok(())
        } else {
            Err(Self::fail("POST", &path, &r))
        }
    }

    /// The last `lines` lines of Ray job `id`'s driver log (empty when unavailable).
    pub fn log_tail(&self, id: &str, lines: usize) -> String {
        let Ok(r) = self.call("GET", &format!("/api/jobs/{id}/logs"), None) else {
            return String::new();
        };
        let text = r.json()["logs"].as_str().unwrap_or("").to_string();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dashboard_addresses_parse() {
        assert_eq!(
            dashboard_of("http://127.0.0.1:8265").ok(),
            Some("127.0.0.1:8265".into())
        );
        assert_eq!(
            dashboard_of("http://head:8265/").ok(),
            Some("head:8265".into())
        );
        for bad in [
            "127.0.0.1:8265",
            "https://h:1",
            "http://h",
            "http://h:x",
            "http://:1",
            "http://h:1/api",
        ] {
            assert!(dashboard_of(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn terminal_statuses() {
        let s = |w: &str| RayStatus {
            status: w.into(),
            message: String::new(),
        };
        assert!(
            s("SUCCEEDED").is_terminal() && s("FAILED").is_terminal() && s("STOPPED").is_terminal()
        );
        assert!(!s("PENDING").is_terminal() && !s("RUNNING").is_terminal());
    }
}
