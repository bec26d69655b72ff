//! Reader for Candide `.wfm` model files (J. Ahlberg, LiTH-ISY-R-2326, Appendix D).
//!
//! The format is read by counts in the report's order, not by section headers, so a
//! file without the optional header comments still reads. Pitfalls handled (see
//! `shared/docs/candide3-format.md`): bytes that are not UTF-8 (read as Latin-1),
//! CRLF line endings, a missing final newline, `-0.000000`, integers used as floats,
//! comment lines that name the units (and the FAPU of FAP units), and the list of
//! unimplemented FAPs that sits between the last AU and the shape units.

use crate::error::{CandideError, Result};
use crate::model::{Model, Unit};
use glam::DVec3;

/// Limits against hostile files: far above Candide's 113 vertices / 184 faces / 65 units.
const MAX_VERTICES: u64 = 65_535;
const MAX_FACES: u64 = 200_000;
const MAX_UNITS: u64 = 10_000;
const MAX_UNIT_ENTRIES: u64 = 65_535;

#[derive(Debug)]
enum LineKind {
    Comment(String),
    Data(Vec<String>),
}

#[derive(Debug)]
struct Line {
    number: usize,
    kind: LineKind,
}

/// Section-header comments of the format: never unit names.
const SECTION_HEADERS: [&str; 9] = [
    "VERTEX LIST:",
    "FACE LIST:",
    "ANIMATION UNITS LIST:",
    "SHAPE UNITS LIST:",
    "ANIMATION PARAMETERS:",
    "SHAPE PARAMETERS:",
    "TEXTURE:",
    "GLOBAL MOTION:",
    "END OF FILE",
];

fn split_lines(bytes: &[u8]) -> Vec<Line> {
    let mut lines = Vec::new();
    for (index, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        // Latin-1: every byte maps to the code point of the same value.
        let text: String = raw.iter().map(|&b| b as char).collect();
        let trimmed = text.trim();
        if trimmed.is_empty() {
            continue;
        }
        let kind = if let Some(comment) = trimmed.strip_prefix('#') {
            LineKind::Comment(comment.trim().to_string())
        } else {
            LineKind::Data(trimmed.split_whitespace().map(str::to_string).collect())
        };
        lines.push(Line {
            number: index + 1,
            kind,
        });
    }
    lines
}

struct Cursor {
    lines: Vec<Line>,
    position: usize,
    /// Comments seen since the last data line, oldest first.
    pending_comments: Vec<String>,
    last_line: usize,
}

impl Cursor {
    /// The next data line, collecting the comments before it.
    fn next_data(&mut self, expecting: &str) -> Result<(usize, Vec<String>)> {
        while let Some(line) = self.lines.get(self.position) {
            self.position += 1;
            self.last_line = line.number;
            match &line.kind {
                LineKind::Comment(text) => self.pending_comments.push(text.clone()),
                LineKind::Data(fields) => return Ok((line.number, fields.clone())),
            }
        }
        Err(CandideError::UnexpectedEnd {
            line: self.last_line,
            message: format!("expected {expecting}"),
        })
    }

    fn at_end_of_data(&self) -> bool {
        self.lines[self.position..]
            .iter()
            .all(|l| matches!(l.kind, LineKind::Comment(_)))
    }

    fn take_names(&mut self) -> Vec<String> {
        std::mem::take(&mut self.pending_comments)
            .into_iter()
            .filter(|c| {
                !c.is_empty()
                    && !SECTION_HEADERS
                        .iter()
                        .any(|h| c.eq_ignore_ascii_case(h) || c.starts_with(h))
            })
            .collect()
    }

    fn count(&mut self, what: &'static str, limit: u64) -> Result<(usize, usize)> {
        let (line, fields) = self.next_data(what)?;
        if fields.len() != 1 {
            return Err(malformed(
                line,
                format!(
                    "expected {what} alone on its line, found {} fields",
                    fields.len()
                ),
            ));
        }
        let value: u64 = fields[0].parse().map_err(|_| {
            malformed(
                line,
                format!("expected {what} (an integer), found {:?}", fields[0]),
            )
        })?;
        if value > limit {
            return Err(CandideError::Limit {
                line,
                what,
                value,
                limit,
            });
        }
        Ok((line, value as usize))
    }
}

fn malformed(line: usize, message: String) -> CandideError {
    CandideError::Malformed { line, message }
}

fn parse_float(line: usize, field: &str, what: &str) -> Result<f64> {
    let value: f64 = field
        .parse()
        .map_err(|_| malformed(line, format!("{what}: {field:?} is not a number")))?;
    if !value.is_finite() {
        return Err(malformed(line, format!("{what}: {field:?} is not finite")));
    }
    Ok(value)
}

fn parse_index(line: usize, field: &str, vertex_count: usize, what: &str) -> Result<u16> {
    let value: usize = field
        .parse()
        .map_err(|_| malformed(line, format!("{what}: {field:?} is not a vertex index")))?;
    if value >= vertex_count {
        return Err(malformed(
            line,
            format!(
                "{what}: vertex index {value} out of range (the model has {vertex_count} vertices)"
            ),
        ));
    }
    Ok(value as u16)
}

fn expect_fields(line: usize, fields: &[String], n: usize, what: &str) -> Result<()> {
    if fields.len() != n {
        return Err(malformed(
            line,
            format!("{what}: expected {n} fields, found {}", fields.len()),
        ));
    }
    Ok(())
}

fn read_units(cursor: &mut Cursor, what: &'static str, vertex_count: usize) -> Result<Vec<Unit>> {
    let (_, count) = cursor.count(what, MAX_UNITS)?;
    cursor.pending_comments.clear();
    let mut units = Vec::with_capacity(count);
    for unit_index in 0..count {
        let (_, entries) = cursor.count("the number of entries of a unit", MAX_UNIT_ENTRIES)?;
        let names = cursor.take_names();
        let name = names
            .first()
            .cloned()
            .unwrap_or_else(|| format!("unit {unit_index}"));
        let fapu = names.get(1).cloned();
        let mut displacements = Vec::with_capacity(entries);
        for _ in 0..entries {
            let (line, fields) = cursor.next_data("a unit entry `vertex dx dy dz`")?;
            expect_fields(line, &fields, 4, "unit entry")?;
            let vertex = parse_index(line, &fields[0], vertex_count, "unit entry")?;
            let d = DVec3::new(
                parse_float(line, &fields[1], "dx")?,
                parse_float(line, &fields[2], "dy")?,
                parse_float(line, &fields[3], "dz")?,
            );
            // A vertex listed twice in one unit adds up (some modified copies do that).
            if let Some(existing) = displacements
                .iter_mut()
                .find(|(v, _): &&mut (u16, DVec3)| *v == vertex)
            {
                existing.1 += d;
            } else {
                displacements.push((vertex, d));
            }
        }
        units.push(Unit {
            name,
            fapu,
            displacements,
        });
    }
    // Comments after the last unit (e.g. "FAPs not implemented") name nothing.
    cursor.pending_comments.clear();
    Ok(units)
}

/// Parses a `.wfm` file from its bytes.
pub fn parse(bytes: &[u8]) -> Result<Model> {
    let lines = split_lines(bytes);
    // The attribution: every comment before the first data line.
    let header: Vec<String> = lines
        .iter()
        .take_while(|l| matches!(l.kind, LineKind::Comment(_)))
        .filter_map(|l| match &l.kind {
            LineKind::Comment(c) if !SECTION_HEADERS.iter().any(|h| c.starts_with(h)) => {
                Some(c.clone())
            }
            _ => None,
        })
        .collect();
    let version = header
        .iter()
        .find(|c| c.to_ascii_lowercase().starts_with("candide"))
        .cloned()
        .unwrap_or_default();
    let mut cursor = Cursor {
        lines,
        position: 0,
        pending_comments: Vec::new(),
        last_line: 0,
    };

    let (_, vertex_count) = cursor.count("the vertex count", MAX_VERTICES)?;
    if vertex_count == 0 {
        return Err(malformed(
            cursor.last_line,
            "a model needs at least one vertex".into(),
        ));
    }
    let mut vertices = Vec::with_capacity(vertex_count);
    for _ in 0..vertex_count {
        let (line, fields) = cursor.next_data("a vertex `x y z`")?;
        expect_fields(line, &fields, 3, "vertex")?;
        vertices.push(DVec3::new(
            parse_float(line, &fields[0], "x")?,
            parse_float(line, &fields[1], "y")?,
            parse_float(line, &fields[2], "z")?,
        ));
    }

    let (_, face_count) = cursor.count("the face count", MAX_FACES)?;
    let mut faces = Vec::with_capacity(face_count);
    for _ in 0..face_count {
        let (line, fields) = cursor.next_data("a face `v0 v1 v2`")?;
        expect_fields(line, &fields, 3, "face")?;
        let face = [
            parse_index(line, &fields[0], vertex_count, "face")?,
            parse_index(line, &fields[1], vertex_count, "face")?,
            parse_index(line, &fields[2], vertex_count, "face")?,
        ];
        if face[0] == face[1] || face[1] == face[2] || face[0] == face[2] {
            return Err(malformed(line, format!("face {face:?} repeats a vertex")));
        }
        faces.push(face);
    }

    let animation_units = read_units(&mut cursor, "the animation unit count", vertex_count)?;
    let shape_units = read_units(&mut cursor, "the shape unit count", vertex_count)?;

    // Optional trailing sections (R: animation/shape parameters, texture, global motion).
    // Candide-3.1.6 has them all empty or identity; read them to reject malformed ones.
    if !cursor.at_end_of_data() {
        for what in ["the animation parameter count", "the shape parameter count"] {
            let (_, n) = cursor.count(what, MAX_UNITS)?;
            for _ in 0..n {
                let (line, fields) = cursor.next_data("a parameter `index value`")?;
                expect_fields(line, &fields, 2, "parameter")?;
                parse_float(line, &fields[1], "parameter value")?;
            }
        }
    }
    if !cursor.at_end_of_data() {
        let (_, n) = cursor.count("the texture coordinate count", MAX_VERTICES)?;
        for _ in 0..n {
            let (line, fields) = cursor.next_data("a texture coordinate `vertex u v`")?;
            expect_fields(line, &fields, 3, "texture coordinate")?;
            parse_index(line, &fields[0], vertex_count, "texture coordinate")?;
        }
        if n > 0 {
            cursor.next_data("the texture file name")?;
        }
    }
    if !cursor.at_end_of_data() {
        for what in ["global rotation", "global scale", "global translation"] {
            let (line, fields) = cursor.next_data(what)?;
            expect_fields(line, &fields, 3, what)?;
            for f in &fields {
                parse_float(line, f, what)?;
            }
        }
    }
    if !cursor.at_end_of_data() {
        let (line, fields) = cursor.next_data("the end of the file")?;
        return Err(malformed(
            line,
            format!(
                "unexpected data after the last section: {:?}",
                fields.join(" ")
            ),
        ));
    }

    Model::new(
        version,
        header,
        vertices,
        faces,
        animation_units,
        shape_units,
    )
}
