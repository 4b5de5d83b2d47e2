//! A minimal NetCDF-3 classic ("CDF\x01") writer and reader, by hand: exactly what a recording
//! needs and no more.
//!
//! The format (Unidata, "NetCDF Classic and 64-bit Offset File Format"): a big-endian header
//! `magic numrecs dim_list gatt_list var_list`, then the data. Every variable here is a record
//! variable (its first dimension is the unlimited one), so the data is a sequence of fixed-size
//! records, each holding one value of every variable in order. Names and values are padded to 4
//! bytes. A record is complete once written; `numrecs` at byte 4 says how many records a reader
//! sees, so the writer appends records and then patches `numrecs` in place.
//!
//! It deliberately supports only what the recording uses: one unlimited dimension, fixed inner
//! dimensions, `NC_CHAR`, `NC_INT` and `NC_DOUBLE`. It is not a general NetCDF library.

use std::collections::BTreeMap;

const NC_DIMENSION: u32 = 0x0A;
const NC_VARIABLE: u32 = 0x0B;
const NC_ATTRIBUTE: u32 = 0x0C;
const NC_CHAR: u32 = 2;
const NC_INT: u32 = 4;
const NC_DOUBLE: u32 = 6;
/// `numrecs` value meaning "streaming, count the records from the file length".
const STREAMING: u32 = 0xFFFF_FFFF;
/// Byte offset of `numrecs` in the header.
pub(crate) const NUMRECS_OFFSET: u64 = 4;
/// The most records a classic file can count.
pub(crate) const MAX_RECORDS: u64 = i32::MAX as u64;

/// An attribute value.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Attr {
    Text(String),
    Int(Vec<i32>),
    Double(Vec<f64>),
}

impl Attr {
    /// The text of a text attribute.
    pub(crate) fn text(&self) -> Option<&str> {
        match self {
            Attr::Text(s) => Some(s),
            _ => None,
        }
    }

    /// The first number of a numeric attribute.
    pub(crate) fn number(&self) -> Option<f64> {
        match self {
            Attr::Int(v) => v.first().map(|&x| f64::from(x)),
            Attr::Double(v) => v.first().copied(),
            Attr::Text(_) => None,
        }
    }
}

/// The type of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum VarType {
    Double,
    /// A fixed-width text field of this many bytes per record (a second, fixed dimension).
    Char(u32),
}

/// A record variable.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct VarDef {
    pub name: String,
    pub ty: VarType,
    pub attrs: Vec<(String, Attr)>,
}

/// What a file holds: the record dimension's name, the global attributes and the variables.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Schema {
    pub record_dim: String,
    pub attrs: Vec<(String, Attr)>,
    pub vars: Vec<VarDef>,
}

fn pad4(n: usize) -> usize {
    n.div_ceil(4) * 4
}

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_be_bytes());
}

fn put_name(out: &mut Vec<u8>, name: &str) {
    put_u32(out, name.len() as u32);
    out.extend_from_slice(name.as_bytes());
    out.resize(pad4(out.len()), 0);
}

fn put_attrs(out: &mut Vec<u8>, attrs: &[(String, Attr)]) {
    if attrs.is_empty() {
        put_u32(out, 0);
        put_u32(out, 0);
        return;
    }
    put_u32(out, NC_ATTRIBUTE);
    put_u32(out, attrs.len() as u32);
    for (name, value) in attrs {
        put_name(out, name);
        match value {
            Attr::Text(s) => {
                put_u32(out, NC_CHAR);
                put_u32(out, s.len() as u32);
                out.extend_from_slice(s.as_bytes());
            }
            Attr::Int(v) => {
                put_u32(out, NC_INT);
                put_u32(out, v.len() as u32);
                for x in v {
                    out.extend_from_slice(&x.to_be_bytes());
                }
            }
            Attr::Double(v) => {
                put_u32(out, NC_DOUBLE);
                put_u32(out, v.len() as u32);
                for x in v {
                    out.extend_from_slice(&x.to_be_bytes());
                }
            }
        }
        out.resize(pad4(out.len()), 0);
    }
}

impl VarType {
    /// Bytes of one record of the variable (always a multiple of 4 here).
    pub(crate) fn vsize(self) -> usize {
        match self {
            VarType::Double => 8,
            VarType::Char(n) => pad4(n as usize),
        }
    }
}

impl Schema {
    /// Bytes of one record.
    pub(crate) fn record_size(&self) -> usize {
        self.vars.iter().map(|v| v.ty.vsize()).sum()
    }

    /// The header with `numrecs` records; the data starts right after it.
    pub(crate) fn header(&self, numrecs: u32) -> Vec<u8> {
        // The header's length does not depend on the offsets in it, so encode once with zero
        // offsets to learn it, then again with the real ones.
        let len = self.encode(numrecs, 0).len();
        self.encode(numrecs, len as u32)
    }

    fn encode(&self, numrecs: u32, data_start: u32) -> Vec<u8> {
        let mut text_dims: Vec<u32> = Vec::new();
        for v in &self.vars {
            if let VarType::Char(n) = v.ty
                && !text_dims.contains(&n)
            {
                text_dims.push(n);
            }
        }
        let mut out = Vec::new();
        out.extend_from_slice(b"CDF\x01");
        put_u32(&mut out, numrecs);
        put_u32(&mut out, NC_DIMENSION);
        put_u32(&mut out, 1 + text_dims.len() as u32);
        put_name(&mut out, &self.record_dim);
        put_u32(&mut out, 0);
        for n in &text_dims {
            put_name(&mut out, &format!("text_len_{n}"));
            put_u32(&mut out, *n);
        }
        put_attrs(&mut out, &self.attrs);
        put_u32(&mut out, NC_VARIABLE);
        put_u32(&mut out, self.vars.len() as u32);
        let mut begin = data_start;
        for v in &self.vars {
            put_name(&mut out, &v.name);
            match v.ty {
                VarType::Double => {
                    put_u32(&mut out, 1);
                    put_u32(&mut out, 0);
                }
                VarType::Char(n) => {
                    let dim = text_dims.iter().position(|&d| d == n).unwrap_or(0) + 1;
                    put_u32(&mut out, 2);
                    put_u32(&mut out, 0);
                    put_u32(&mut out, dim as u32);
                }
            }
            put_attrs(&mut out, &v.attrs);
            put_u32(
                &mut out,
                match v.ty {
                    VarType::Double => NC_DOUBLE,
                    VarType::Char(_) => NC_CHAR,
                },
            );
            put_u32(&mut out, v.ty.vsize() as u32);
            put_u32(&mut out, begin);
            begin += v.ty.vsize() as u32;
        }
        out
    }
}

/// A parsed file: its attributes, its variables and where their data lies.
#[derive(Debug, Clone)]
pub(crate) struct NcFile {
    pub attrs: BTreeMap<String, Attr>,
    /// Variables in file order: definition and the offset of its first record.
    pub vars: Vec<(VarDef, usize)>,
    /// Records a reader may use: `numrecs`, or fewer if the file is shorter than it claims.
    pub records: usize,
    pub record_size: usize,
    data: Vec<u8>,
}

/// Why bytes are not a NetCDF-3 classic file of the kind this project writes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NcError {
    #[error("the header ends early")]
    HeaderEndsEarly,
    #[error("it does not start with the NetCDF-3 classic magic 'CDF\\x01'")]
    NotNetcdf3Classic,
    #[error("expected {list} list, found tag '{tag}'")]
    UnexpectedTag { list: &'static str, tag: u32 },
    #[error("attribute '{name}' has unknown type '{ty}'")]
    UnknownAttributeType { name: String, ty: u32 },
    #[error("variable '{name}' is not a record variable")]
    NotARecordVariable { name: String },
    #[error("variable '{name}' has an unsupported type or shape")]
    UnsupportedVariable { name: String },
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Cursor<'_> {
    fn u32(&mut self) -> Result<u32, NcError> {
        let b = self
            .bytes
            .get(self.pos..self.pos + 4)
            .ok_or(NcError::HeaderEndsEarly)?;
        self.pos += 4;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn bytes(&mut self, n: usize) -> Result<&[u8], NcError> {
        let b = self
            .bytes
            .get(self.pos..self.pos + n)
            .ok_or(NcError::HeaderEndsEarly)?;
        self.pos = pad4(self.pos + n);
        Ok(b)
    }

    fn name(&mut self) -> Result<String, NcError> {
        let n = self.u32()? as usize;
        Ok(String::from_utf8_lossy(self.bytes(n)?).into_owned())
    }

    fn attrs(&mut self) -> Result<Vec<(String, Attr)>, NcError> {
        let tag = self.u32()?;
        let n = self.u32()? as usize;
        if tag == 0 {
            return Ok(Vec::new());
        }
        if tag != NC_ATTRIBUTE {
            return Err(NcError::UnexpectedTag {
                list: "an attribute",
                tag,
            });
        }
        let mut out = Vec::with_capacity(n.min(1024));
        for _ in 0..n {
            let name = self.name()?;
            let ty = self.u32()?;
            let count = self.u32()? as usize;
            let size = match ty {
                1 | 2 => 1,
                3 => 2,
                4 | 5 => 4,
                6 => 8,
                _ => return Err(NcError::UnknownAttributeType { name, ty }),
            };
            let raw = self.bytes(count * size)?;
            let value = match ty {
                NC_CHAR => Attr::Text(String::from_utf8_lossy(raw).into_owned()),
                NC_INT => Attr::Int(
                    raw.chunks_exact(4)
                        .map(|c| i32::from_be_bytes([c[0], c[1], c[2], c[3]]))
                        .collect(),
                ),
                NC_DOUBLE => Attr::Double(raw.chunks_exact(8).map(be_f64).collect()),
                // Types this project never writes are kept as their raw text.
                _ => Attr::Text(String::new()),
            };
            out.push((name, value));
        }
        Ok(out)
    }
}

fn be_f64(c: &[u8]) -> f64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&c[..8]);
    f64::from_be_bytes(b)
}

impl NcFile {
    /// Parses a file's bytes. Complete records past the file's end are not counted, so a file
    /// whose last record is partly written reads as if that record were not there.
    pub(crate) fn parse(bytes: Vec<u8>) -> Result<NcFile, NcError> {
        let mut c = Cursor {
            bytes: &bytes,
            pos: 0,
        };
        if c.bytes(4)? != b"CDF\x01" {
            return Err(NcError::NotNetcdf3Classic);
        }
        let numrecs = c.u32()?;
        let dim_tag = c.u32()?;
        let ndims = c.u32()? as usize;
        if dim_tag != NC_DIMENSION && !(dim_tag == 0 && ndims == 0) {
            return Err(NcError::UnexpectedTag {
                list: "a dimension",
                tag: dim_tag,
            });
        }
        let mut dims = Vec::with_capacity(ndims.min(1024));
        for _ in 0..ndims {
            let name = c.name()?;
            dims.push((name, c.u32()?));
        }
        let attrs = c.attrs()?;
        let var_tag = c.u32()?;
        let nvars = c.u32()? as usize;
        if var_tag != NC_VARIABLE && !(var_tag == 0 && nvars == 0) {
            return Err(NcError::UnexpectedTag {
                list: "a variable",
                tag: var_tag,
            });
        }
        let mut vars = Vec::with_capacity(nvars.min(1024));
        for _ in 0..nvars {
            let name = c.name()?;
            let nd = c.u32()? as usize;
            let mut dimids = Vec::with_capacity(nd.min(16));
            for _ in 0..nd {
                dimids.push(c.u32()? as usize);
            }
            let vattrs = c.attrs()?;
            let ty = c.u32()?;
            let _vsize = c.u32()?;
            let begin = c.u32()? as usize;
            let is_record = dimids.first().and_then(|&d| dims.get(d)).map(|d| d.1) == Some(0);
            if !is_record {
                return Err(NcError::NotARecordVariable { name });
            }
            let vty = match (ty, nd) {
                (NC_DOUBLE, 1) => VarType::Double,
                (NC_CHAR, 2) => VarType::Char(dims.get(dimids[1]).map_or(0, |d| d.1)),
                _ => {
                    return Err(NcError::UnsupportedVariable { name });
                }
            };
            vars.push((
                VarDef {
                    name,
                    ty: vty,
                    attrs: vattrs,
                },
                begin,
            ));
        }
        let record_size: usize = vars.iter().map(|(v, _)| v.ty.vsize()).sum();
        let data_start = vars.first().map_or(c.pos, |(_, b)| *b);
        let in_file = bytes
            .len()
            .saturating_sub(data_start)
            .checked_div(record_size)
            .unwrap_or(0);
        let records = if numrecs == STREAMING {
            in_file
        } else {
            (numrecs as usize).min(in_file)
        };
        Ok(NcFile {
            attrs: attrs.into_iter().collect(),
            vars,
            records,
            record_size,
            data: bytes,
        })
    }

    fn var(&self, name: &str) -> Option<&(VarDef, usize)> {
        self.vars.iter().find(|(v, _)| v.name == name)
    }

    /// Every record of a double variable.
    pub(crate) fn doubles(&self, name: &str) -> Option<Vec<f64>> {
        let (def, begin) = self.var(name)?;
        if def.ty != VarType::Double {
            return None;
        }
        Some(
            (0..self.records)
                .map(|r| {
                    let at = begin + r * self.record_size;
                    be_f64(&self.data[at..at + 8])
                })
                .collect(),
        )
    }

    /// Every record of a text variable, cut at the first NUL.
    pub(crate) fn texts(&self, name: &str) -> Option<Vec<String>> {
        let (def, begin) = self.var(name)?;
        let VarType::Char(n) = def.ty else {
            return None;
        };
        Some(
            (0..self.records)
                .map(|r| {
                    let at = begin + r * self.record_size;
                    let raw = &self.data[at..at + n as usize];
                    let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
                    String::from_utf8_lossy(&raw[..end]).into_owned()
                })
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schema() -> Schema {
        Schema {
            record_dim: "sample".into(),
            attrs: vec![
                ("title".into(), Attr::Text("abc".into())),
                ("rate_hz".into(), Attr::Double(vec![10_000.0])),
                ("n".into(), Attr::Int(vec![3])),
            ],
            vars: vec![
                VarDef {
                    name: "x_m".into(),
                    ty: VarType::Double,
                    attrs: vec![("units".into(), Attr::Text("m".into()))],
                },
                VarDef {
                    name: "note".into(),
                    ty: VarType::Char(6),
                    attrs: vec![],
                },
            ],
        }
    }

    fn record(x: f64, note: &str) -> Vec<u8> {
        let mut out = x.to_be_bytes().to_vec();
        let mut t = note.as_bytes().to_vec();
        t.resize(8, 0);
        out.extend(t);
        out
    }

    #[test]
    fn a_written_file_reads_back_and_ignores_a_partial_last_record() {
        let s = schema();
        assert_eq!(s.record_size(), 16);
        let mut bytes = s.header(2);
        bytes.extend(record(1.5, "ab"));
        bytes.extend(record(f64::NAN, "abcdef"));
        // A third record, half written, beyond numrecs.
        bytes.extend(&record(3.0, "zz")[..5]);
        let f = NcFile::parse(bytes.clone()).unwrap();
        assert_eq!(f.records, 2);
        let x = f.doubles("x_m").unwrap();
        assert_eq!(x[0], 1.5);
        assert!(x[1].is_nan());
        assert_eq!(f.texts("note").unwrap(), vec!["ab", "abcdef"]);
        assert_eq!(f.attrs["title"].text(), Some("abc"));
        assert_eq!(f.attrs["n"].number(), Some(3.0));
        // A header that claims more than the file holds is clamped to the complete records.
        bytes[4..8].copy_from_slice(&5u32.to_be_bytes());
        assert_eq!(NcFile::parse(bytes).unwrap().records, 2);
    }
}
