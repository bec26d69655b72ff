//! Malformed `.wfm` files give line-numbered errors, never panics.

use candide::{CandideError, Model, CANDIDE3_WFM};

fn text() -> String {
    String::from_utf8_lossy(CANDIDE3_WFM).into_owned()
}

fn error_of(s: &str) -> CandideError {
    Model::from_wfm(s.as_bytes()).expect_err("must be rejected")
}

fn line_of(e: &CandideError) -> usize {
    match e {
        CandideError::Malformed { line, .. }
        | CandideError::UnexpectedEnd { line, .. }
        | CandideError::Limit { line, .. } => *line,
        other => panic!("unexpected error kind {other:?}"),
    }
}

#[test]
fn bad_number_names_its_line() {
    let t = text();
    let lines: Vec<&str> = t.lines().collect();
    let vertex_line = lines.iter().position(|l| l.trim() == "113").unwrap() + 2; // 2nd vertex
    let mut broken: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    broken[vertex_line - 1] = "0.0 abc 0.1".into();
    let e = error_of(&broken.join("\n"));
    assert_eq!(line_of(&e), vertex_line, "{e}");
    assert!(e.to_string().contains("abc"));
}

#[test]
fn face_index_out_of_range() {
    let t = text().replacen(
        "# FACE LIST:\n184\n0   11  1\n",
        "# FACE LIST:\n184\n0 11 200\n",
        1,
    );
    assert!(t.contains("0 11 200"));
    let e = error_of(&t);
    assert!(e.to_string().contains("out of range"), "{e}");
}

#[test]
fn absurd_count_is_a_limit_error() {
    let t = text().replacen("\n113\n", "\n999999999999\n", 1);
    assert!(matches!(error_of(&t), CandideError::Limit { .. }));
}

#[test]
fn wrong_field_count() {
    let t = text().replacen("# FACE LIST:\n184\n", "# FACE LIST:\n184\n1 2\n", 1);
    let e = error_of(&t);
    assert!(e.to_string().contains("expected 3 fields"), "{e}");
}

#[test]
fn empty_and_garbage_inputs() {
    for input in [
        &b""[..],
        b"# only a comment",
        b"hello world",
        b"\xff\xfe\x00\x01",
        b"3\n1 2 3\n",
    ] {
        assert!(Model::from_wfm(input).is_err());
    }
}

#[test]
fn every_truncation_is_an_error_not_a_panic() {
    let bytes = CANDIDE3_WFM;
    // Everything before the last shape-unit entry is an incomplete model; after it,
    // the trailing sections are optional, so a cut there may read.
    let t = text();
    let sections_end = t.find("# ANIMATION PARAMETERS:").unwrap();
    let last_entry = t[..sections_end].trim_end().rfind('\n').unwrap();
    for cut in (0..bytes.len()).step_by(3) {
        let result = Model::from_wfm(&bytes[..cut]);
        if cut < last_entry {
            assert!(result.is_err(), "truncation at {cut} accepted");
        }
    }
}

#[test]
fn random_byte_flips_never_panic() {
    let mut state = 12345u64;
    for _ in 0..300 {
        let mut b = CANDIDE3_WFM.to_vec();
        for _ in 0..4 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let i = (state >> 33) as usize % b.len();
            b[i] = (state >> 13) as u8;
        }
        let _ = Model::from_wfm(&b);
    }
}
