//! `multipart/form-data` bodies for the object database's upload route.

/// A body of text `fields` and PNG `files` (`(field name, bytes)`, each sent as
/// `<i>.png`), and its content type.
pub fn form(fields: &[(&str, &str)], files: &[(&str, Vec<u8>)]) -> (Vec<u8>, String) {
    let boundary = "aviary-test-boundary-12345";
    let mut b = Vec::new();
    for (k, v) in fields {
        b.extend_from_slice(
            format!("--{boundary}\r\nContent-Disposition: form-data; name=\"{k}\"\r\n\r\n{v}\r\n")
                .as_bytes(),
        );
    }
    for (i, (k, bytes)) in files.iter().enumerate() {
        b.extend_from_slice(
            format!(
                "--{boundary}\r\nContent-Disposition: form-data; name=\"{k}\"; filename=\"{i}.png\"\r\nContent-Type: image/png\r\n\r\n"
            )
            .as_bytes(),
        );
        b.extend_from_slice(bytes);
        b.extend_from_slice(b"\r\n");
    }
    b.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    (b, format!("multipart/form-data; boundary={boundary}"))
}
