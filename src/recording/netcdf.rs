//! A minimal NetCDF-3 classic ("CDF\x01") writer and reader, by hand: exactly what a recording
//! needs and no more.
//!
//! The format (Unidata, "NetCDF Classic and 64-bit Offset File Format"): a big-endian header
//! `magic numrecs dim_list gatt_list var_list`, then the data. Every variable here is a record
//! variable (its first dimension is the unlimited one), so the data is a sequence of fixed-size
//! records, each holding one value (or one fixed-length row) of every variable in order. Names
//! and values are padded to 4 bytes. A record is complete once written; `numrecs` at byte 4 says
//! how many records a reader sees, so the writer appends records and then patches `numrecs` in
//! place.
//!
//! It deliberately supports only what the recording uses: one unlimited dimension, fixed inner
//! dimensions, `NC_CHAR`, `NC_INT` (attributes), `NC_FLOAT` and `NC_DOUBLE`. It is not a
//! general NetCDF library.
//!
//! The reader does not trust the header: [`NcFile::open`] checks every field against the file
//! and against the layout this writer produces (dimension ids in range, one record dimension
//! first, a type and `vsize` that agree, each variable's `begin` right after the previous
//! one's data and after the header) and refuses a file that disagrees with an error naming the
//! field. It reads at most [`MAX_HEADER_BYTES`] of header and then one record at a time
//! ([`NcFile::read_records`]), so its memory does not grow with the file.

use std::collections::BTreeMap;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

const NC_DIMENSION: u32 = 0x0A;
const NC_VARIABLE: u32 = 0x0B;
const NC_ATTRIBUTE: u32 = 0x0C;
const NC_CHAR: u32 = 2;
const NC_INT: u32 = 4;
const NC_FLOAT: u32 = 5;
const NC_DOUBLE: u32 = 6;
/// `numrecs` value meaning "streaming, count the records from the file length".
const STREAMING: u32 = 0xFFFF_FFFF;
/// Byte offset of `numrecs` in the header.
pub(crate) const NUMRECS_OFFSET: u64 = 4;
/// The most records a classic file can count.
pub(crate) const MAX_RECORDS: u64 = i32::MAX as u64;
/// The longest header the reader accepts (a recording's is a few tens of kB: the profiles).
pub(crate) const MAX_HEADER_BYTES: usize = 4 << 20;
/// The most dimensions, attributes or variables in one list, and the most values of one
/// attribute that the reader accepts before it calls the header corrupt.
const MAX_LIST: usize = 4096;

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

/// The type of a variable's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum NcType {
    /// Bytes of text.
    Char,
    /// IEEE single precision.
    Float,
    /// IEEE double precision.
    Double,
}

impl NcType {
    fn code(self) -> u32 {
        match self {
            NcType::Char => NC_CHAR,
            NcType::Float => NC_FLOAT,
            NcType::Double => NC_DOUBLE,
        }
    }

    fn size(self) -> usize {
        match self {
            NcType::Char => 1,
            NcType::Float => 4,
            NcType::Double => 8,
        }
    }
}

/// A record variable: one value per record, or one row of `inner.1` values along the fixed
/// dimension named `inner.0`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct VarDef {
    pub name: String,
    pub ty: NcType,
    pub inner: Option<(String, u32)>,
    pub attrs: Vec<(String, Attr)>,
}

impl VarDef {
    /// Values per record.
    pub(crate) fn count(&self) -> usize {
        self.inner.as_ref().map_or(1, |d| d.1 as usize)
    }

    /// Bytes of one record of the variable (padded to 4).
    pub(crate) fn vsize(&self) -> usize {
        pad4(self.count() * self.ty.size())
    }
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

impl Schema {
    /// Bytes of one record.
    pub(crate) fn record_size(&self) -> usize {
        self.vars.iter().map(VarDef::vsize).sum()
    }

    /// The fixed dimensions, in the order of their first use.
    fn inner_dims(&self) -> Vec<(String, u32)> {
        let mut dims: Vec<(String, u32)> = Vec::new();
        for d in self.vars.iter().filter_map(|v| v.inner.clone()) {
            if !dims.iter().any(|x| x.0 == d.0) {
                dims.push(d);
            }
        }
        dims
    }

    /// The header with `numrecs` records; the data starts right after it.
    pub(crate) fn header(&self, numrecs: u32) -> Vec<u8> {
        // The header's length does not depend on the offsets in it, so encode once with zero
        // offsets to learn it, then again with the real ones.
        let len = self.encode(numrecs, 0).len();
        self.encode(numrecs, len as u32)
    }

    fn encode(&self, numrecs: u32, data_start: u32) -> Vec<u8> {
        let dims = self.inner_dims();
        let mut out = Vec::new();
        out.extend_from_slice(b"CDF\x01");
        put_u32(&mut out, numrecs);
        put_u32(&mut out, NC_DIMENSION);
        put_u32(&mut out, 1 + dims.len() as u32);
        put_name(&mut out, &self.record_dim);
        put_u32(&mut out, 0);
        for (name, len) in &dims {
            put_name(&mut out, name);
            put_u32(&mut out, *len);
        }
        put_attrs(&mut out, &self.attrs);
        put_u32(&mut out, NC_VARIABLE);
        put_u32(&mut out, self.vars.len() as u32);
        let mut begin = data_start;
        for v in &self.vars {
            put_name(&mut out, &v.name);
            match &v.inner {
                None => {
                    put_u32(&mut out, 1);
                    put_u32(&mut out, 0);
                }
                Some((name, _)) => {
                    let dim = dims.iter().position(|d| &d.0 == name).unwrap_or(0) + 1;
                    put_u32(&mut out, 2);
                    put_u32(&mut out, 0);
                    put_u32(&mut out, dim as u32);
                }
            }
            put_attrs(&mut out, &v.attrs);
            put_u32(&mut out, v.ty.code());
            put_u32(&mut out, v.vsize() as u32);
            put_u32(&mut out, begin);
            begin += v.vsize() as u32;
        }
        out
    }
}

/// Why a file is not a NetCDF-3 classic file of the kind this project writes.
#[derive(Debug, thiserror::Error)]
pub enum NcError {
    #[error("cannot read it")]
    Io(#[from] std::io::Error),
    #[error("the header ends early, in '{field}'")]
    HeaderEndsEarly { field: String },
    #[error("it does not start with the NetCDF-3 classic magic 'CDF\\x01'")]
    NotNetcdf3Classic,
    #[error("the header field '{field}' is '{value}': {reason}")]
    BadField {
        field: String,
        value: u64,
        reason: &'static str,
    },
}

/// A header field that is not what the layout needs.
fn bad(field: impl Into<String>, value: impl Into<u64>, reason: &'static str) -> NcError {
    NcError::BadField {
        field: field.into(),
        value: value.into(),
        reason,
    }
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Cursor<'_> {
    fn u32(&mut self, field: &str) -> Result<u32, NcError> {
        let b = self
            .bytes
            .get(self.pos..self.pos + 4)
            .ok_or_else(|| NcError::HeaderEndsEarly {
                field: field.to_string(),
            })?;
        self.pos += 4;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A count of list entries or values, bounded so that a corrupt one cannot ask for memory.
    fn count(&mut self, field: &str) -> Result<usize, NcError> {
        let n = self.u32(field)?;
        if n as usize > MAX_LIST {
            return Err(bad(field, n, "more than the reader accepts"));
        }
        Ok(n as usize)
    }

    fn bytes(&mut self, n: usize, field: &str) -> Result<&[u8], NcError> {
        let b = self
            .pos
            .checked_add(n)
            .and_then(|end| self.bytes.get(self.pos..end))
            .ok_or_else(|| NcError::HeaderEndsEarly {
                field: field.to_string(),
            })?;
        self.pos = pad4(self.pos + n);
        Ok(b)
    }

    fn name(&mut self, field: &str) -> Result<String, NcError> {
        let n = self.u32(field)?;
        if n == 0 || n > 256 {
            return Err(bad(field, n, "a name is 1 to 256 bytes long"));
        }
        let raw = self.bytes(n as usize, field)?;
        String::from_utf8(raw.to_vec()).map_err(|_| bad(field, n, "the name is not UTF-8"))
    }

    fn attrs(&mut self, owner: &str) -> Result<Vec<(String, Attr)>, NcError> {
        let tag_field = format!("{owner} attribute list tag");
        let tag = self.u32(&tag_field)?;
        let n = self.count(&format!("{owner} attribute count"))?;
        if tag == 0 && n == 0 {
            return Ok(Vec::new());
        }
        if tag != NC_ATTRIBUTE {
            return Err(bad(tag_field, tag, "not the attribute tag"));
        }
        let mut out = Vec::with_capacity(n);
        for k in 0..n {
            let name = self.name(&format!("{owner} attribute {k} name"))?;
            let field = format!("{owner} attribute '{name}'");
            let ty = self.u32(&format!("{field} type"))?;
            let count = self.u32(&format!("{field} length"))? as usize;
            let size = match ty {
                1 | 2 => 1,
                3 => 2,
                4 | 5 => 4,
                6 => 8,
                _ => return Err(bad(format!("{field} type"), ty, "not a NetCDF-3 type")),
            };
            let raw = self.bytes(count.saturating_mul(size), &format!("{field} value"))?;
            let value = match ty {
                NC_CHAR => Attr::Text(String::from_utf8_lossy(raw).into_owned()),
                NC_INT => Attr::Int(
                    raw.chunks_exact(4)
                        .map(|c| i32::from_be_bytes([c[0], c[1], c[2], c[3]]))
                        .collect(),
                ),
                NC_DOUBLE => Attr::Double(raw.chunks_exact(8).map(be_f64).collect()),
                // Types this project never writes are kept as empty text.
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

fn be_f32(c: &[u8]) -> f32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&c[..4]);
    f32::from_be_bytes(b)
}

/// An open file: its attributes, its variables and where their data lies. The data is read
/// record by record on demand.
#[derive(Debug)]
pub(crate) struct NcFile {
    pub attrs: BTreeMap<String, Attr>,
    /// Variables in file order, with their offset within a record.
    pub vars: Vec<(VarDef, usize)>,
    /// Records a reader may use: `numrecs`, or fewer if the file is shorter than it claims.
    pub records: u64,
    pub record_size: usize,
    data_start: u64,
    file: File,
}

impl NcFile {
    /// Opens and checks the file at `path`. Complete records past the file's end are not
    /// counted, so a file whose last record is partly written (or that was cut short) reads as
    /// the records it holds whole.
    pub(crate) fn open(path: &Path) -> Result<NcFile, NcError> {
        let file = File::open(path)?;
        let len = file.metadata()?.len();
        let mut head = vec![0u8; (len as usize).min(MAX_HEADER_BYTES)];
        file.read_exact_at(&mut head, 0)?;
        Self::parse(&head, len, file)
    }

    fn parse(head: &[u8], file_len: u64, file: File) -> Result<NcFile, NcError> {
        let mut c = Cursor {
            bytes: head,
            pos: 0,
        };
        if c.bytes(4, "magic")? != b"CDF\x01" {
            return Err(NcError::NotNetcdf3Classic);
        }
        let numrecs = c.u32("numrecs")?;
        let dim_tag = c.u32("dimension list tag")?;
        let ndims = c.count("dimension count")?;
        if dim_tag != NC_DIMENSION {
            return Err(bad("dimension list tag", dim_tag, "not the dimension tag"));
        }
        let mut dims = Vec::with_capacity(ndims);
        for k in 0..ndims {
            let name = c.name(&format!("dimension {k} name"))?;
            let field = format!("dimension '{name}' length");
            let length = c.u32(&field)?;
            if (k == 0) != (length == 0) {
                return Err(bad(
                    field,
                    length,
                    "the first dimension, and only it, is the record dimension (length 0)",
                ));
            }
            dims.push((name, length));
        }
        if dims.is_empty() {
            return Err(bad("dimension count", 0u32, "there is no record dimension"));
        }
        let attrs = c.attrs("global")?;
        let var_tag = c.u32("variable list tag")?;
        let nvars = c.count("variable count")?;
        if var_tag != NC_VARIABLE || nvars == 0 {
            return Err(bad(
                "variable list tag",
                var_tag,
                "not the variable tag of a non-empty list",
            ));
        }
        let mut defs = Vec::with_capacity(nvars);
        for k in 0..nvars {
            let name = c.name(&format!("variable {k} name"))?;
            let field = |f: &str| format!("variable '{name}' {f}");
            let nd = c.u32(&field("dimension count"))?;
            if !(1..=2).contains(&nd) {
                return Err(bad(field("dimension count"), nd, "not 1 or 2"));
            }
            let rec_dim = c.u32(&field("dimension id 0"))?;
            if rec_dim != 0 {
                return Err(bad(
                    field("dimension id 0"),
                    rec_dim,
                    "not the record dimension",
                ));
            }
            let inner = if nd == 2 {
                let id = c.u32(&field("dimension id 1"))?;
                match dims.get(id as usize) {
                    Some(d) if id > 0 => Some(d.clone()),
                    _ => {
                        return Err(bad(
                            field("dimension id 1"),
                            id,
                            "not a fixed dimension of the file",
                        ));
                    }
                }
            } else {
                None
            };
            let vattrs = c.attrs(&format!("variable '{name}'"))?;
            let ty_code = c.u32(&field("type"))?;
            let ty = match (ty_code, inner.is_some()) {
                (NC_DOUBLE, _) => NcType::Double,
                (NC_FLOAT, _) => NcType::Float,
                (NC_CHAR, true) => NcType::Char,
                _ => {
                    return Err(bad(
                        field("type"),
                        ty_code,
                        "not a type this layout uses (double, float, or text with a length)",
                    ));
                }
            };
            let def = VarDef {
                name: name.clone(),
                ty,
                inner,
                attrs: vattrs,
            };
            let vsize = c.u32(&field("vsize"))?;
            if vsize as usize != def.vsize() {
                return Err(bad(
                    field("vsize"),
                    vsize,
                    "does not match the type and shape",
                ));
            }
            let begin = c.u32(&field("begin"))?;
            defs.push((def, u64::from(begin)));
        }
        // The data starts after the header, and each variable's part of a record right after
        // the previous one's: anything else would read header bytes, or bytes of another
        // variable, as data.
        let header_end = c.pos as u64;
        let data_start = defs[0].1;
        let mut vars = Vec::with_capacity(defs.len());
        let mut at = 0usize;
        for (k, (def, begin)) in defs.into_iter().enumerate() {
            let expected = data_start + at as u64;
            let reason = if k == 0 {
                (begin < header_end || begin > header_end + 4096)
                    .then_some("the data does not start right after the header")
            } else {
                (begin != expected).then_some("not right after the previous variable's data")
            };
            if let Some(reason) = reason {
                return Err(bad(format!("variable '{}' begin", def.name), begin, reason));
            }
            let size = def.vsize();
            vars.push((def, at));
            at += size;
        }
        let record_size = at;
        let in_file = file_len.saturating_sub(data_start) / record_size as u64;
        let records = if numrecs == STREAMING {
            in_file
        } else {
            u64::from(numrecs).min(in_file)
        };
        Ok(NcFile {
            attrs: attrs.into_iter().collect(),
            vars,
            records,
            record_size,
            data_start,
            file,
        })
    }

    /// The index of the variable `name`.
    pub(crate) fn var_index(&self, name: &str) -> Option<usize> {
        self.vars.iter().position(|(v, _)| v.name == name)
    }

    /// Reads records `first..first + n` (clamped to the records there are) into `buf`; returns
    /// how many were read.
    pub(crate) fn read_records(
        &self,
        first: u64,
        n: usize,
        buf: &mut Vec<u8>,
    ) -> Result<usize, NcError> {
        let n = (n as u64).min(self.records.saturating_sub(first)) as usize;
        buf.resize(n * self.record_size, 0);
        self.file
            .read_exact_at(buf, self.data_start + first * self.record_size as u64)?;
        Ok(n)
    }

    /// Value `j` of variable `var` in `record` (one record's bytes), as f64 (NaN for text).
    pub(crate) fn value(&self, record: &[u8], var: usize, j: usize) -> f64 {
        let (def, off) = &self.vars[var];
        let at = off + j * def.ty.size();
        match def.ty {
            NcType::Double => be_f64(&record[at..at + 8]),
            NcType::Float => f64::from(be_f32(&record[at..at + 4])),
            NcType::Char => f64::NAN,
        }
    }

    /// The text of variable `var` in `record`, cut at the first NUL.
    pub(crate) fn text(&self, record: &[u8], var: usize) -> String {
        let (def, off) = &self.vars[var];
        let raw = &record[*off..off + def.count()];
        let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
        String::from_utf8_lossy(&raw[..end]).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schema() -> Schema {
        Schema {
            record_dim: "block".into(),
            attrs: vec![
                ("title".into(), Attr::Text("abc".into())),
                ("rate_hz".into(), Attr::Double(vec![10_000.0])),
                ("n".into(), Attr::Int(vec![3])),
            ],
            vars: vec![
                VarDef {
                    name: "x_m".into(),
                    ty: NcType::Double,
                    inner: None,
                    attrs: vec![("units".into(), Attr::Text("m".into()))],
                },
                VarDef {
                    name: "y_m".into(),
                    ty: NcType::Float,
                    inner: Some(("two".into(), 2)),
                    attrs: vec![],
                },
                VarDef {
                    name: "note".into(),
                    ty: NcType::Char,
                    inner: Some(("text_len".into(), 6)),
                    attrs: vec![],
                },
            ],
        }
    }

    fn record(x: f64, y: [f32; 2], note: &str) -> Vec<u8> {
        let mut out = x.to_be_bytes().to_vec();
        for v in y {
            out.extend(v.to_be_bytes());
        }
        let mut t = note.as_bytes().to_vec();
        t.resize(8, 0);
        out.extend(t);
        out
    }

    fn write(tag: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("alc-nc-unit-{}-{tag}.nc", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        p
    }

    #[test]
    fn a_written_file_reads_back_and_ignores_a_partial_last_record() {
        let s = schema();
        assert_eq!(s.record_size(), 24);
        let mut bytes = s.header(2);
        bytes.extend(record(1.5, [0.25, -1.0], "ab"));
        bytes.extend(record(f64::NAN, [f32::NAN, 3.0], "abcdef"));
        // A third record, half written, beyond numrecs.
        bytes.extend(&record(3.0, [0.0; 2], "zz")[..5]);
        let p = write("ok", &bytes);
        let f = NcFile::open(&p).unwrap();
        assert_eq!(f.records, 2);
        let mut buf = Vec::new();
        assert_eq!(f.read_records(0, 5, &mut buf).unwrap(), 2);
        let (r0, r1) = buf.split_at(f.record_size);
        assert_eq!(f.value(r0, 0, 0), 1.5);
        assert_eq!(f.value(r0, 1, 1), -1.0);
        assert!(f.value(r1, 0, 0).is_nan());
        assert_eq!(f.text(r1, 2), "abcdef");
        assert_eq!(f.attrs["title"].text(), Some("abc"));
        assert_eq!(f.attrs["n"].number(), Some(3.0));
        // A header that claims more than the file holds is clamped to the complete records.
        bytes[4..8].copy_from_slice(&5u32.to_be_bytes());
        let p = write("more", &bytes);
        assert_eq!(NcFile::open(&p).unwrap().records, 2);
        // A `begin` pointing into the header is refused, naming the field.
        let h = s.header(2).len();
        let mut bad_begin = bytes.clone();
        // The last variable's `begin` is the header's last 4 bytes.
        bad_begin[h - 4..h].copy_from_slice(&0u32.to_be_bytes());
        let p = write("begin", &bad_begin);
        let e = NcFile::open(&p).unwrap_err().to_string();
        assert!(e.contains("variable 'note' begin"), "{e}");
        let _ = std::fs::remove_file(p);
    }
}
