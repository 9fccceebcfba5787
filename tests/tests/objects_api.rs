//! The object database over HTTP and the CLI: the built-in objects are listed with crops
//! that decode; a held-out object, its crops rendered by `aviary objects render`, is added
//! through a multipart upload (and another through `aviary objects add`), survives a
//! restart, and is deleted; every bad upload answers 4xx naming its field and stores
//! nothing. Every answer matches the OpenAPI document.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use aviary_tests::multipart::form;
use aviary_tests::openapi::Spec;
use aviary_tests::server::{Response, Server, aviary_bin, request};

const TOKEN: &str = "objects-test-token-7";

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aviary-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn post(server: &Server, body: &[u8], content_type: &str) -> Response {
    request(
        &server.addr,
        "POST",
        "/v1/objects",
        Some(TOKEN),
        &[("Content-Type", content_type)],
        Some(body),
    )
}

/// Renders crops of landmark `name` with the CLI; returns the PNG files and the phrases.
fn render(name: &str, out: &Path) -> (Vec<PathBuf>, Vec<String>) {
    let o = Command::new(aviary_bin())
        .args(["objects", "render", name, "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let files = v["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| PathBuf::from(p.as_str().unwrap()))
        .collect();
    let phrases = v["phrases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap().to_string())
        .collect();
    (files, phrases)
}

/// The names of the object store's directories that are not hidden caches.
fn stored_dirs(data: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(data.join("objects"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| !n.starts_with(".builtin-"))
        .collect();
    v.sort();
    v
}

/// A bad upload: its text fields, its files, the status and the field it must name.
type BadUpload<'a> = (
    Vec<(&'a str, &'a str)>,
    Vec<(&'a str, Vec<u8>)>,
    u16,
    &'a str,
);

#[test]
fn objects_are_listed_added_over_http_and_the_cli_and_bad_uploads_store_nothing() {
    let dir = tmp("objects");
    let data = dir.join("data");
    let mut server = Server::start(&data, TOKEN, &[]);
    let api = Spec::fetch(&server);

    the_builtin_objects_list_and_render_their_crops(&server, &api);

    // A held-out object's crops and phrases, from the CLI.
    let (files, phrases) = render("navy-stump", &dir.join("crops"));
    assert_eq!(files.len(), 5);
    let pngs: Vec<(&str, Vec<u8>)> = files
        .iter()
        .map(|p| ("image", std::fs::read(p).unwrap()))
        .collect();
    let phrase_fields: Vec<(&str, &str)> = phrases.iter().map(|p| ("phrase", p.as_str())).collect();

    let mut fields_ok: Vec<(&str, &str)> = vec![("name", "navy-stump")];
    fields_ok.extend(&phrase_fields);
    bad_uploads_answer_4xx_and_store_nothing(
        &server,
        &api,
        &data,
        &pngs,
        &phrase_fields,
        &fields_ok,
    );

    // A good upload.
    let (body, ctype) = form(&fields_ok, &pngs);
    let r = post(&server, &body, &ctype);
    api.check("POST", "/v1/objects", &r);
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let added = r.json();
    assert_eq!(added["name"], "navy-stump");
    assert_eq!(added["builtin"], false);
    assert_eq!(added["images"].as_array().unwrap().len(), 5);
    assert_eq!(added["phrases"].as_array().unwrap().len(), phrases.len());
    let again = post(&server, &body, &ctype);
    assert_eq!(again.status, 409);
    assert_eq!(again.json()["field"], "name");
    // Its first crop is the uploaded one (already 32 x 32: stored as it came).
    let got = server.request("GET", "/v1/objects/navy-stump/images/0", None);
    assert_eq!(got.status, 200);
    assert_eq!(
        image::load_from_memory(&got.body).unwrap().to_rgb8(),
        image::load_from_memory(&pngs[0].1).unwrap().to_rgb8()
    );

    let added_phrases = the_cli_adds_an_object_and_lists_both(&server, &dir);

    // Both survive a restart.
    server.kill();
    let server = Server::start(&data, TOKEN, &[]);
    let r = server.request("GET", "/v1/objects/gold-cairn", None);
    api.check("GET", "/v1/objects/{name}", &r);
    assert_eq!(r.status, 200);
    assert_eq!(r.json()["phrases"].as_array().unwrap().len(), added_phrases);
    assert_eq!(stored_dirs(&data), ["gold-cairn", "navy-stump"]);

    // Deleting: built-in ones are refused, user ones go with their files.
    let r = server.request("DELETE", "/v1/objects/planter", None);
    api.check("DELETE", "/v1/objects/{name}", &r);
    assert_eq!(r.status, 409);
    let r = server.request("DELETE", "/v1/objects/navy-stump", None);
    api.check("DELETE", "/v1/objects/{name}", &r);
    assert_eq!(r.status, 204);
    let r = server.request("GET", "/v1/objects/navy-stump", None);
    api.check("GET", "/v1/objects/{name}", &r);
    assert_eq!(r.status, 404);
    assert_eq!(
        server
            .request("DELETE", "/v1/objects/navy-stump", None)
            .status,
        404
    );
    assert_eq!(stored_dirs(&data), ["gold-cairn"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The built-in objects, without the held-out ones; their crops render on request.
fn the_builtin_objects_list_and_render_their_crops(server: &Server, api: &Spec) {
    // The built-in objects, without the held-out ones; their crops render on request.
    let r = server.request("GET", "/v1/objects", None);
    api.check("GET", "/v1/objects", &r);
    let list = r.json();
    let names: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["name"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"planter") && names.contains(&"tombstone"));
    assert!(
        !names.contains(&"navy-stump"),
        "held-out objects are not built in"
    );
    let planter = &list.as_array().unwrap()[names.iter().position(|n| *n == "planter").unwrap()];
    assert_eq!(planter["builtin"], true);
    assert!(planter["phrases"].as_array().unwrap().len() >= 5);
    let url = planter["images"][0].as_str().unwrap();
    let img = server.request("GET", url, None);
    api.check("GET", "/v1/objects/{name}/images/{i}", &img);
    assert_eq!(img.status, 200);
    let decoded = image::load_from_memory(&img.body).unwrap();
    assert_eq!((decoded.width(), decoded.height()), (32, 32));
    let missing = server.request("GET", "/v1/objects/planter/images/99", None);
    api.check("GET", "/v1/objects/{name}/images/{i}", &missing);
    assert_eq!(missing.status, 404);
    let not_number = server.request("GET", "/v1/objects/planter/images/x", None);
    assert_eq!(not_number.status, 400);
}

/// Bad uploads: each 4xx names its field, and nothing is stored.
fn bad_uploads_answer_4xx_and_store_nothing(
    server: &Server,
    api: &Spec,
    data: &Path,
    pngs: &[(&str, Vec<u8>)],
    phrase_fields: &[(&str, &str)],
    fields_ok: &[(&str, &str)],
) {
    // Bad uploads: each 4xx names its field, and nothing is stored.
    let before = server.request("GET", "/v1/objects", None).json();
    let garbage = [("image", b"not an image at all".to_vec())];
    let bad_image: Vec<(&str, Vec<u8>)> = pngs[..2]
        .iter()
        .cloned()
        .chain(garbage.iter().cloned())
        .chain(pngs[2..].iter().cloned())
        .collect();
    let cases: Vec<BadUpload> = vec![
        (phrase_fields.to_vec(), pngs.to_vec(), 422, "name"),
        (
            [vec![("name", "Navy Stump")], phrase_fields.to_vec()].concat(),
            pngs.to_vec(),
            422,
            "name",
        ),
        (
            [vec![("name", "navy-stump")], phrase_fields[..4].to_vec()].concat(),
            pngs.to_vec(),
            422,
            "phrase",
        ),
        (fields_ok.to_vec(), pngs[..4].to_vec(), 422, "image"),
        (fields_ok.to_vec(), bad_image, 422, "image[2]"),
        (
            [fields_ok.to_vec(), vec![("colour", "navy")]].concat(),
            pngs.to_vec(),
            422,
            "colour",
        ),
        (
            [vec![("name", "planter")], phrase_fields.to_vec()].concat(),
            pngs.to_vec(),
            409,
            "name",
        ),
    ];
    for (fields, files, status, field) in &cases {
        let (body, ctype) = form(fields, files);
        let r = post(server, &body, &ctype);
        api.check("POST", "/v1/objects", &r);
        assert_eq!(
            r.status,
            *status,
            "{field}: {}",
            String::from_utf8_lossy(&r.body)
        );
        assert_eq!(
            r.json()["field"],
            *field,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
        assert_eq!(server.request("GET", "/v1/objects", None).json(), before);
        assert!(stored_dirs(data).is_empty(), "{:?}", stored_dirs(data));
    }
    let (body, _) = form(fields_ok, pngs);
    let r = post(server, &body, "application/json");
    api.check("POST", "/v1/objects", &r);
    assert_eq!(r.status, 415);
    assert!(stored_dirs(data).is_empty());
}

/// The CLI adds another held-out object, refuses a bad one, and lists both added ones.
/// Returns the phrases the added object was given.
fn the_cli_adds_an_object_and_lists_both(server: &Server, dir: &Path) -> usize {
    // The CLI adds another held-out object and lists both.
    let (files2, phrases2) = render("gold-cairn", &dir.join("crops2"));
    let mut cmd = Command::new(aviary_bin());
    cmd.args(["objects", "add", "gold-cairn", "--server"])
        .arg(format!("http://{}", server.addr))
        .args(["--token", TOKEN, "--image"])
        .args(&files2)
        .arg("--phrase")
        .args(&phrases2);
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new(aviary_bin())
        .args(["objects", "add", "bad-one", "--server"])
        .arg(format!("http://{}", server.addr))
        .args(["--token", TOKEN, "--image"])
        .args(&files2[..2])
        .arg("--phrase")
        .args(&phrases2)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("image"));
    let o = Command::new(aviary_bin())
        .args(["objects", "list", "--server"])
        .arg(format!("http://{}", server.addr))
        .args(["--token", TOKEN])
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("navy-stump") && table.contains("gold-cairn"),
        "{table}"
    );
    assert!(!table.contains("bad-one"));
    phrases2.len()
}
