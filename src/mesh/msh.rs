//! A reader for gmsh's MSH 4.1 format, ASCII and binary (little-endian, 8-byte `size_t`).
//!
//! Only what a single-volume mesh needs is read: `$MeshFormat`, `$PhysicalNames`,
//! `$Entities`, `$Nodes`, `$Elements`. Other sections are skipped. The reader never
//! trusts a count in the file for an allocation larger than the remaining bytes can
//! hold, so a garbled or hostile header cannot exhaust memory; every failure is a
//! [`MshError`] with the line (ASCII) or byte offset (binary) where it happened.

use std::collections::HashMap;

/// What went wrong while parsing, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MshError {
    #[error("{at}: {what}")]
    Syntax { at: String, what: String },
    #[error("unsupported MSH version {0} (triaxfem reads MSH 4.1; re-export with `-format msh41`)")]
    Version(String),
    #[error("missing section ${0}")]
    MissingSection(&'static str),
}

/// A block of elements of one type on one geometric entity.
#[derive(Debug, Clone)]
pub struct ElementBlock {
    pub entity_dim: i32,
    pub entity_tag: i32,
    pub element_type: i32,
    pub nodes_per_element: usize,
    pub tags: Vec<u64>,
    /// `tags.len() * nodes_per_element` node tags, in gmsh order.
    pub connectivity: Vec<u64>,
}

/// The content of an MSH 4.1 file, in gmsh's numbering.
#[derive(Debug, Clone, Default)]
pub struct RawMsh {
    pub binary: bool,
    /// `(dim, physical tag) → name`
    pub physical_names: HashMap<(i32, i32), String>,
    /// `(dim, entity tag) → physical tags`
    pub entity_physicals: HashMap<(i32, i32), Vec<i32>>,
    pub node_tags: Vec<u64>,
    pub node_coords: Vec<[f64; 3]>,
    pub element_blocks: Vec<ElementBlock>,
}

/// Nodes per element for the gmsh element types this reader accepts in a file
/// (points, lines, triangles, tetrahedra of order 1 and 2, plus the common other
/// linear types so that they can be named in an error instead of failing to parse).
pub fn nodes_per_element(element_type: i32) -> Option<usize> {
    Some(match element_type {
        1 => 2,   // 2-node line
        2 => 3,   // 3-node triangle
        3 => 4,   // 4-node quadrangle
        4 => 4,   // 4-node tetrahedron
        5 => 8,   // 8-node hexahedron
        6 => 6,   // 6-node prism
        7 => 5,   // 5-node pyramid
        8 => 3,   // 3-node line
        9 => 6,   // 6-node triangle
        10 => 9,  // 9-node quadrangle
        11 => 10, // 10-node tetrahedron
        15 => 1,  // point
        16 => 8,  // 8-node quadrangle
        17 => 20, // 20-node hexahedron
        29 => 20, // 20-node tetrahedron
        _ => return None,
    })
}

/// Human name of a gmsh element type, for messages.
pub fn element_type_name(element_type: i32) -> String {
    match element_type {
        1 => "2-node line".into(),
        2 => "3-node triangle".into(),
        3 => "4-node quadrangle".into(),
        4 => "4-node tetrahedron".into(),
        5 => "8-node hexahedron".into(),
        6 => "6-node prism".into(),
        7 => "5-node pyramid".into(),
        8 => "3-node line".into(),
        9 => "6-node triangle".into(),
        10 => "9-node quadrangle".into(),
        11 => "10-node tetrahedron".into(),
        15 => "point".into(),
        16 => "8-node quadrangle".into(),
        17 => "20-node hexahedron".into(),
        29 => "20-node tetrahedron".into(),
        t => format!("gmsh element type {t}"),
    }
}

struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    binary: bool,
}

impl<'a> Cursor<'a> {
    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn at(&self) -> String {
        if self.binary {
            format!("byte {}", self.pos)
        } else {
            let line = 1 + self.data[..self.pos.min(self.data.len())].iter().filter(|&&b| b == b'\n').count();
            format!("line {line}")
        }
    }

    fn err<T>(&self, what: impl Into<String>) -> Result<T, MshError> {
        Err(MshError::Syntax { at: self.at(), what: what.into() })
    }

    fn skip_ws(&mut self) {
        while self.pos < self.data.len() && self.data[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
    }

    /// Next whitespace-separated ASCII token.
    fn token(&mut self) -> Result<&'a str, MshError> {
        self.skip_ws();
        let start = self.pos;
        while self.pos < self.data.len() && !self.data[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        if start == self.pos {
            return self.err("unexpected end of file");
        }
        std::str::from_utf8(&self.data[start..self.pos]).or_else(|_| self.err("invalid text (not UTF-8)"))
    }

    /// Rest of the current line (without the newline), moving past it.
    fn line(&mut self) -> Result<&'a str, MshError> {
        if self.pos >= self.data.len() {
            return self.err("unexpected end of file");
        }
        let start = self.pos;
        while self.pos < self.data.len() && self.data[self.pos] != b'\n' {
            self.pos += 1;
        }
        let end = self.pos;
        if self.pos < self.data.len() {
            self.pos += 1;
        }
        let s = std::str::from_utf8(&self.data[start..end]).or_else(|_| self.err("invalid text (not UTF-8)"))?;
        Ok(s.trim_end_matches('\r'))
    }

    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], MshError> {
        if self.remaining() < N {
            return self.err("unexpected end of file inside binary data");
        }
        let mut b = [0u8; N];
        b.copy_from_slice(&self.data[self.pos..self.pos + N]);
        self.pos += N;
        Ok(b)
    }

    fn parse<T: std::str::FromStr>(&mut self, what: &str) -> Result<T, MshError> {
        let tok = self.token()?;
        match tok.parse() {
            Ok(v) => Ok(v),
            Err(_) => self.err(format!("expected {what}, found '{}'", truncate(tok))),
        }
    }

    /// A C `int`.
    fn int(&mut self) -> Result<i32, MshError> {
        if self.binary {
            Ok(i32::from_le_bytes(self.bytes()?))
        } else {
            self.parse("an integer")
        }
    }

    /// A `size_t`.
    fn size(&mut self) -> Result<u64, MshError> {
        if self.binary {
            Ok(u64::from_le_bytes(self.bytes()?))
        } else {
            self.parse("a non-negative integer")
        }
    }

    fn float(&mut self) -> Result<f64, MshError> {
        if self.binary {
            Ok(f64::from_le_bytes(self.bytes()?))
        } else {
            self.parse("a number")
        }
    }

    /// A count that must fit in what is left of the file: each item takes at least
    /// `min_values` values, i.e. 4 bytes each in binary and 2 (digit + separator) in ASCII.
    fn count(&mut self, what: &str, min_values: usize) -> Result<usize, MshError> {
        let n = self.size()?;
        let per_value = if self.binary { 4 } else { 2 };
        if n > (self.remaining() / (per_value * min_values.max(1))) as u64 {
            return self.err(format!("{what} count {n} is larger than the rest of the file can hold"));
        }
        Ok(n as usize)
    }

    /// Expect the `$EndName` line (after optional whitespace).
    fn end(&mut self, name: &str) -> Result<(), MshError> {
        self.skip_ws();
        let want = format!("$End{name}");
        let got = self.line()?;
        if got.trim() != want {
            return self.err(format!("expected {want}, found '{}'", truncate(got.trim())));
        }
        Ok(())
    }
}

fn truncate(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

/// Parse an MSH 4.1 file from its bytes.
pub fn parse(data: &[u8]) -> Result<RawMsh, MshError> {
    let mut c = Cursor { data, pos: 0, binary: false };
    let mut raw = RawMsh::default();
    let (mut seen_format, mut seen_nodes, mut seen_elements) = (false, false, false);
    loop {
        c.skip_ws();
        if c.pos >= data.len() {
            break;
        }
        c.binary = false;
        let header_pos = c.pos;
        let header = c.line()?.trim().to_string();
        let name = header.strip_prefix('$');
        if !seen_format && name != Some("MeshFormat") {
            c.pos = header_pos;
            return c.err(format!("expected $MeshFormat, found '{}' (not an MSH file?)", truncate(&header)));
        }
        let Some(name) = name else {
            c.pos = header_pos;
            return c.err(format!("expected a section header such as $Nodes, found '{}'", truncate(&header)));
        };
        c.binary = raw.binary && matches!(name, "Entities" | "Nodes" | "Elements");
        match name {
            "MeshFormat" => {
                let line = c.line()?;
                let parts: Vec<&str> = line.split_whitespace().collect();
                if parts.len() != 3 {
                    return c.err(format!("malformed $MeshFormat line '{}'", truncate(line)));
                }
                if parts[0] != "4.1" {
                    return Err(MshError::Version(parts[0].to_string()));
                }
                raw.binary = match parts[1] {
                    "0" => false,
                    "1" => true,
                    other => return c.err(format!("unknown file type '{other}' in $MeshFormat")),
                };
                if parts[2] != "8" {
                    return c.err(format!("data size {} is not supported (need 8-byte size_t)", parts[2]));
                }
                if raw.binary {
                    c.binary = true;
                    let one = c.int()?;
                    if one != 1 {
                        return c.err("binary file is not little-endian");
                    }
                }
                c.binary = false;
                c.end("MeshFormat")?;
                seen_format = true;
            }
            "PhysicalNames" => {
                let n = c.count("physical name", 3)?;
                for _ in 0..n {
                    let dim: i32 = c.parse("a dimension")?;
                    let tag: i32 = c.parse("a physical tag")?;
                    c.skip_ws();
                    let rest = c.line()?.trim();
                    let name = rest.trim_matches('"').to_string();
                    raw.physical_names.insert((dim, tag), name);
                }
                c.end("PhysicalNames")?;
            }
            "Entities" => {
                read_entities(&mut c, &mut raw)?;
                c.binary = false;
                c.end("Entities")?;
            }
            "Nodes" => {
                read_nodes(&mut c, &mut raw)?;
                c.binary = false;
                c.end("Nodes")?;
                seen_nodes = true;
            }
            "Elements" => {
                read_elements(&mut c, &mut raw)?;
                c.binary = false;
                c.end("Elements")?;
                seen_elements = true;
            }
            "PartitionedEntities" => return c.err("partitioned meshes are not supported"),
            other => {
                // Skip an unknown section: find its end marker.
                let marker = format!("$End{other}");
                let rest = &data[c.pos..];
                match find(rest, marker.as_bytes()) {
                    Some(i) => c.pos += i + marker.len(),
                    None => return c.err(format!("section ${other} has no {marker}")),
                }
            }
        }
    }
    if !seen_format {
        return Err(MshError::MissingSection("MeshFormat"));
    }
    if !seen_nodes {
        return Err(MshError::MissingSection("Nodes"));
    }
    if !seen_elements {
        return Err(MshError::MissingSection("Elements"));
    }
    Ok(raw)
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

fn read_entities(c: &mut Cursor, raw: &mut RawMsh) -> Result<(), MshError> {
    let counts = [c.count("point", 5)?, c.count("curve", 9)?, c.count("surface", 9)?, c.count("volume", 9)?];
    for (dim, &n) in counts.iter().enumerate() {
        for _ in 0..n {
            let tag = c.int()?;
            let nbox = if dim == 0 { 3 } else { 6 };
            for _ in 0..nbox {
                c.float()?;
            }
            let nphys = c.count("physical tag", 1)?;
            let mut phys = Vec::with_capacity(nphys);
            for _ in 0..nphys {
                phys.push(c.int()?);
            }
            if dim > 0 {
                let nb = c.count("bounding entity", 1)?;
                for _ in 0..nb {
                    c.int()?;
                }
            }
            if !phys.is_empty() {
                raw.entity_physicals.insert((dim as i32, tag), phys);
            }
        }
    }
    Ok(())
}

fn read_nodes(c: &mut Cursor, raw: &mut RawMsh) -> Result<(), MshError> {
    let blocks = c.count("node block", 4)?;
    let total = c.count("node", 4)?;
    let _min_tag = c.size()?;
    let _max_tag = c.size()?;
    raw.node_tags.reserve(total);
    raw.node_coords.reserve(total);
    for _ in 0..blocks {
        let dim = c.int()?;
        let _entity = c.int()?;
        let parametric = c.int()?;
        let n = c.count("node", 4)?;
        if parametric != 0 && parametric != 1 {
            return c.err(format!("parametric flag must be 0 or 1, found {parametric}"));
        }
        let start = raw.node_tags.len();
        for _ in 0..n {
            raw.node_tags.push(c.size()?);
        }
        for i in 0..n {
            let x = [c.float()?, c.float()?, c.float()?];
            if !x.iter().all(|v| v.is_finite()) {
                return c.err(format!("node {} has a non-finite coordinate", raw.node_tags[start + i]));
            }
            if parametric == 1 {
                for _ in 0..dim.clamp(0, 3) {
                    c.float()?;
                }
            }
            raw.node_coords.push(x);
        }
    }
    if raw.node_tags.len() != total {
        return c.err(format!("$Nodes header announces {total} nodes, blocks hold {}", raw.node_tags.len()));
    }
    Ok(())
}

fn read_elements(c: &mut Cursor, raw: &mut RawMsh) -> Result<(), MshError> {
    let blocks = c.count("element block", 4)?;
    let total = c.count("element", 2)?;
    let _min_tag = c.size()?;
    let _max_tag = c.size()?;
    let mut seen = 0usize;
    for _ in 0..blocks {
        let entity_dim = c.int()?;
        let entity_tag = c.int()?;
        let element_type = c.int()?;
        let Some(npe) = nodes_per_element(element_type) else {
            return c.err(format!("unsupported element type {element_type}"));
        };
        let n = c.count("element", npe + 1)?;
        let mut tags = Vec::with_capacity(n);
        let mut connectivity = Vec::with_capacity(n * npe);
        for _ in 0..n {
            tags.push(c.size()?);
            for _ in 0..npe {
                connectivity.push(c.size()?);
            }
        }
        seen += n;
        raw.element_blocks.push(ElementBlock {
            entity_dim,
            entity_tag,
            element_type,
            nodes_per_element: npe,
            tags,
            connectivity,
        });
    }
    if seen != total {
        return c.err(format!("$Elements header announces {total} elements, blocks hold {seen}"));
    }
    Ok(())
}
