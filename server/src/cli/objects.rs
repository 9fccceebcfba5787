//! `aviary objects list|add|delete|render`: the few-shot object database of a running
//! server (`list`, `add`, `delete`, through its HTTP API), and rendering a landmark's crops
//! locally (`render`: e.g. a held-out object's, to add it).

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use aviary_proto::objects::ObjectInfo;
use aviary_sim::object_database::MIN_IMAGES;
use aviary_sim::object_database::builtin::database_phrases;
use aviary_sim::object_database::crops::render_crops;
use aviary_sim::render::Renderer;
use aviary_sim::world::landmarks::find;
use aviary_sim::world::novel_objects::{is_held_out, novel_objects};

use super::UsageError;
use super::remote::{Connection, check};

/// Arguments of `aviary objects`.
#[derive(Debug, Args)]
pub struct ObjectsArgs {
    #[command(subcommand)]
    command: ObjectsCommand,
}

#[derive(Debug, Subcommand)]
enum ObjectsCommand {
    /// List the server's objects (name, built in or not, phrases).
    List {
        /// Print the server's JSON instead of a table.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        conn: Connection,
    },
    /// Add an object: at least 5 images (PNG or JPEG, showing the object) and 5 phrases.
    Add {
        /// Object name (lower-case letters, digits and single hyphens).
        name: String,
        /// Image files (repeat, or list several after one --image).
        #[arg(long = "image", num_args = 1.., required = true)]
        images: Vec<PathBuf>,
        /// Referring phrases (repeat, or list several after one --phrase).
        #[arg(long = "phrase", num_args = 1.., required = true)]
        phrases: Vec<String>,
        #[command(flatten)]
        conn: Connection,
    },
    /// Delete a user object.
    Delete {
        /// Object name.
        name: String,
        #[command(flatten)]
        conn: Connection,
    },
    /// Render crops of a landmark aviary knows (catalogue or novel, held-out ones included)
    /// to PNG files, and print its phrases: what `add` needs.
    Render {
        /// Landmark name (`aviary objects list` for built-in ones; an unknown name lists the
        /// held-out novel objects, `<colour>-<stump|container|pagoda|rocket|hourglass|cairn>`).
        name: String,
        /// Output directory (`0.png`, `1.png`, ...).
        #[arg(long)]
        out: PathBuf,
        /// Number of crops.
        #[arg(long, default_value_t = MIN_IMAGES)]
        n: usize,
        /// Seed of the viewpoints and lighting.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// Runs `aviary objects`.
pub fn run(a: ObjectsArgs) -> anyhow::Result<()> {
    match a.command {
        ObjectsCommand::List { json, conn } => list(json, &conn),
        ObjectsCommand::Add {
            name,
            images,
            phrases,
            conn,
        } => add(&name, &images, &phrases, &conn),
        ObjectsCommand::Delete { name, conn } => {
            if aviary_sim::object_database::validate_name(&name).is_err() {
                return Err(UsageError(format!("NAME: {name:?} is not an object name")).into());
            }
            check(
                conn.request("DELETE", &format!("/v1/objects/{name}"), None)?,
                "delete",
            )?;
            println!("deleted {name}");
            Ok(())
        }
        ObjectsCommand::Render { name, out, n, seed } => render(&name, &out, n, seed),
    }
}

fn list(json: bool, conn: &Connection) -> anyhow::Result<()> {
    let r = check(conn.request("GET", "/v1/objects", None)?, "objects")?;
    if json {
        println!("{}", String::from_utf8_lossy(&r.body));
        return Ok(());
    }
    let objects: Vec<ObjectInfo> =
        serde_json::from_slice(&r.body).context("the server's object list")?;
    println!("{:<24} {:<8} {:>6}  PHRASES", "NAME", "BUILTIN", "IMAGES");
    for o in &objects {
        println!(
            "{:<24} {:<8} {:>6}  {}",
            o.name,
            if o.builtin { "yes" } else { "no" },
            o.images.len(),
            o.phrases.join(", ")
        );
    }
    Ok(())
}

/// A `multipart/form-data` body: text fields and files.
fn multipart(
    boundary: &str,
    fields: &[(&str, String)],
    files: &[(&str, String, &str, Vec<u8>)],
) -> Vec<u8> {
    let mut b = Vec::new();
    for (name, value) in fields {
        b.extend_from_slice(
            format!("--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"\r\n\r\n")
                .as_bytes(),
        );
        b.extend_from_slice(value.as_bytes());
        b.extend_from_slice(b"\r\n");
    }
    for (name, filename, mime, bytes) in files {
        b.extend_from_slice(
            format!(
                "--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"; \
                 filename=\"{filename}\"\r\nContent-Type: {mime}\r\n\r\n"
            )
            .as_bytes(),
        );
        b.extend_from_slice(bytes);
        b.extend_from_slice(b"\r\n");
    }
    b.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    b
}

fn add(
    name: &str,
    images: &[PathBuf],
    phrases: &[String],
    conn: &Connection,
) -> anyhow::Result<()> {
    let mut files = Vec::with_capacity(images.len());
    for (i, p) in images.iter().enumerate() {
        let bytes = std::fs::read(p)
            .map_err(|e| UsageError(format!("--image[{i}]: {}: {e}", p.display())))?;
        let mime = match image::guess_format(&bytes) {
            Ok(image::ImageFormat::Png) => "image/png",
            Ok(image::ImageFormat::Jpeg) => "image/jpeg",
            _ => {
                return Err(UsageError(format!(
                    "--image[{i}]: {} is not a PNG or JPEG file",
                    p.display()
                ))
                .into());
            }
        };
        // Only the base name travels, with quotes and line breaks taken out.
        let filename: String = p
            .file_name()
            .map(|f| f.to_string_lossy().to_string())
            .unwrap_or_default()
            .chars()
            .filter(|c| !matches!(c, '"' | '\r' | '\n' | '\\'))
            .collect();
        files.push(("image", filename, mime, bytes));
    }
    let mut fields = vec![("name", name.to_string())];
    fields.extend(phrases.iter().map(|p| ("phrase", p.clone())));
    let mut nonce = [0u8; 12];
    aviary_server::token::random_bytes(&mut nonce);
    let boundary = format!(
        "aviary-{}",
        nonce.iter().map(|b| format!("{b:02x}")).collect::<String>()
    );
    let body = multipart(&boundary, &fields, &files);
    let content_type = format!("multipart/form-data; boundary={boundary}");
    let r = check(
        conn.request_with(
            "POST",
            "/v1/objects",
            &[("Content-Type", content_type.as_str())],
            Some(&body),
        )?,
        "add",
    )?;
    println!("{}", String::from_utf8_lossy(&r.body));
    Ok(())
}

fn render(name: &str, out: &std::path::Path, n: usize, seed: u64) -> anyhow::Result<()> {
    let def = find(name).ok_or_else(|| {
        let held_out: Vec<&str> = novel_objects()
            .iter()
            .filter(|d| is_held_out(d.name))
            .map(|d| d.name)
            .collect();
        UsageError(format!(
            "NAME: no landmark {name:?} (built-in names: aviary objects list; held-out novel \
             objects: {})",
            held_out.join(", ")
        ))
    })?;
    if n == 0 || n > 64 {
        return Err(UsageError("--n: must be 1..=64".into()).into());
    }
    std::fs::create_dir_all(out)
        .map_err(|e| UsageError(format!("--out: {}: {e}", out.display())))?;
    let mut renderer = Renderer::new().context("creating the renderer")?;
    let crops = render_crops(&mut renderer, def, 1.0, n, seed)?;
    let mut files = Vec::with_capacity(crops.len());
    for (i, c) in crops.iter().enumerate() {
        let p = out.join(format!("{i}.png"));
        c.save(&p)
            .map_err(|e| UsageError(format!("--out: {}: {e}", p.display())))?;
        files.push(p);
    }
    println!(
        "{}",
        serde_json::json!({"name": def.name, "images": files, "phrases": database_phrases(def)})
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multipart_bodies_frame_every_part() {
        let b = multipart(
            "XyZ",
            &[("name", "boat".into()), ("phrase", "the boat".into())],
            &[("image", "a.png".into(), "image/png", vec![1, 2, 3])],
        );
        let text = String::from_utf8_lossy(&b);
        assert!(
            text.starts_with(
                "--XyZ\r\nContent-Disposition: form-data; name=\"name\"\r\n\r\nboat\r\n"
            )
        );
        assert!(text.contains("name=\"image\"; filename=\"a.png\"\r\nContent-Type: image/png\r\n\r\n\u{1}\u{2}\u{3}\r\n"));
        assert!(text.ends_with("--XyZ--\r\n"));
    }
}
