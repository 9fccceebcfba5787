//! A minimal blocking HTTP/1.1 client over std sockets (requests, chunked bodies,
//! Server-Sent Events): what `aviary submit/jobs/logs/download` and the end-to-end tests use
//! to talk to a server. One request per connection (`Connection: close`).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::time::Duration;

/// An HTTP response.
#[derive(Debug, Clone)]
pub struct Response {
    /// Status code.
    pub status: u16,
    /// Headers, names lower-cased.
    pub headers: Vec<(String, String)>,
    /// Body (de-chunked).
    pub body: Vec<u8>,
}

impl Response {
    /// The body as JSON (`Null` when it is not JSON).
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or(serde_json::Value::Null)
    }

    /// A header's value.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }
}

fn connect(addr: &str) -> std::io::Result<TcpStream> {
    let s = TcpStream::connect(addr)?;
    s.set_read_timeout(Some(Duration::from_secs(600)))?;
    Ok(s)
}

fn write_request(
    s: &mut TcpStream,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
    body: Option<&[u8]>,
) -> std::io::Result<()> {
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
    if let Some(t) = token {
        req.push_str(&format!("Authorization: Bearer {t}\r\n"));
    }
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if let Some(b) = body {
        // JSON unless the caller says otherwise (multipart uploads).
        if !headers
            .iter()
            .any(|(k, _)| k.eq_ignore_ascii_case("content-type"))
        {
            req.push_str("Content-Type: application/json\r\n");
        }
        req.push_str(&format!("Content-Length: {}\r\n", b.len()));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes())?;
    if let Some(b) = body {
        // The server may answer (413) before reading everything; ignore a reset here.
        let _ = s.write_all(b);
    }
    Ok(())
}

fn read_head(r: &mut BufReader<TcpStream>) -> std::io::Result<(u16, Vec<(String, String)>)> {
    let mut line = String::new();
    r.read_line(&mut line)?;
    let status = line
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .ok_or_else(|| std::io::Error::other(format!("bad status line {line:?}")))?;
    let mut headers = Vec::new();
    loop {
        let mut h = String::new();
        r.read_line(&mut h)?;
        let h = h.trim_end();
        if h.is_empty() {
            break;
        }
        if let Some((k, v)) = h.split_once(':') {
            headers.push((k.trim().to_ascii_lowercase(), v.trim().to_string()));
        }
    }
    Ok((status, headers))
}

/// Reads a chunked body, calling `on_chunk` with each chunk as it arrives.
fn read_chunked(r: &mut BufReader<TcpStream>, mut on_chunk: impl FnMut(&[u8]) -> bool) {
    loop {
        let mut size = String::new();
        if r.read_line(&mut size).unwrap_or(0) == 0 {
            return;
        }
        let n =
            usize::from_str_radix(size.trim().split(';').next().unwrap_or("0"), 16).unwrap_or(0);
        if n == 0 {
            return;
        }
        let mut buf = vec![0u8; n];
        if r.read_exact(&mut buf).is_err() {
            return;
        }
        let mut crlf = [0u8; 2];
        let _ = r.read_exact(&mut crlf);
        if !on_chunk(&buf) {
            return;
        }
    }
}

/// One request on a fresh connection.
pub fn request(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
    body: Option<&[u8]>,
) -> std::io::Result<Response> {
    let mut s = connect(addr)?;
    write_request(&mut s, method, path, token, headers, body)?;
    let mut r = BufReader::new(s);
    let (status, headers) = read_head(&mut r)?;
    let mut body = Vec::new();
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    if chunked {
        read_chunked(&mut r, |c| {
            body.extend_from_slice(c);
            true
        });
    } else if let Some(n) = headers
        .iter()
        .find(|(k, _)| k == "content-length")
        .and_then(|(_, v)| v.parse::<usize>().ok())
    {
        // Some servers keep the connection open despite `Connection: close`.
        body.resize(n, 0);
        r.read_exact(&mut body)?;
    } else {
        let _ = r.read_to_end(&mut body);
    }
    Ok(Response {
        status,
        headers,
        body,
    })
}

/// One Server-Sent Event.
#[derive(Debug, Clone)]
pub struct SseEvent {
    /// `id:`.
    pub id: Option<u64>,
    /// `data:` parsed as JSON.
    pub data: serde_json::Value,
}

/// Follows an SSE stream until the server ends it (or `stop` says so), returning every event.
pub fn follow_sse(
    addr: &str,
    path: &str,
    token: &str,
    last_event_id: Option<u64>,
    mut stop: impl FnMut(&SseEvent) -> bool,
) -> std::io::Result<(u16, Vec<SseEvent>)> {
    let mut s = connect(addr)?;
    let lei = last_event_id.map(|v| v.to_string());
    let mut hs = vec![("Accept", "text/event-stream")];
    if let Some(v) = &lei {
        hs.push(("Last-Event-ID", v.as_str()));
    }
    write_request(&mut s, "GET", path, Some(token), &hs, None)?;
    let mut r = BufReader::new(s);
    let (status, headers) = read_head(&mut r)?;
    let mut events = Vec::new();
    if status != 200 {
        return Ok((status, events));
    }
    if !headers
        .iter()
        .any(|(k, v)| k == "content-type" && v.starts_with("text/event-stream"))
    {
        return Err(std::io::Error::other("the answer is not text/event-stream"));
    }
    let mut pending = String::new();
    let (mut id, mut data) = (None, String::new());
    read_chunked(&mut r, |chunk| {
        pending.push_str(&String::from_utf8_lossy(chunk));
        while let Some(pos) = pending.find('\n') {
            let line: String = pending.drain(..=pos).collect();
            let line = line.trim_end_matches(['\r', '\n']);
            if line.is_empty() {
                if !data.is_empty() {
                    let ev = SseEvent {
                        id,
                        data: serde_json::from_str(&data)
                            .unwrap_or(serde_json::Value::String(data.clone())),
                    };
                    let done = stop(&ev);
                    events.push(ev);
                    if done {
                        return false;
                    }
                }
                id = None;
                data.clear();
            } else if let Some(v) = line.strip_prefix("id:") {
                id = v.trim().parse().ok();
            } else if let Some(v) = line.strip_prefix("data:") {
                data.push_str(v.trim_start());
            }
        }
        true
    });
    Ok((status, events))
}
