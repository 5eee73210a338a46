//! A bounds-checked reader of the FlatBuffers wire format: tables through their vtables, vectors,
//! strings and union members, every offset checked before it is followed.
//!
//! Why not the `flatbuffers` crate: its safe reading goes through generated code and a verifier,
//! and its `Table::get` is `unsafe` without them. nfc reads a fixed subset of one schema
//! (`schema.rs`), and one checked accessor per wire type keeps every access safe with no generated
//! code and no `unsafe`. Nothing here recurses or loops on file contents except over a vector's
//! elements, whose count is bounded by the file size, so a malformed file can neither hang the
//! reader nor make it allocate more than the file's size.

/// What went wrong, as a message naming the byte offset.
pub type ReadResult<T> = std::result::Result<T, String>;

/// Reads `N` bytes at `pos`.
fn bytes_at<const N: usize>(buf: &[u8], pos: usize) -> ReadResult<[u8; N]> {
    pos.checked_add(N)
        .and_then(|end| buf.get(pos..end))
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| {
            format!(
                "offset {pos} is past the end of the file ({} bytes)",
                buf.len()
            )
        })
}

fn u16_at(buf: &[u8], pos: usize) -> ReadResult<u16> {
    bytes_at(buf, pos).map(u16::from_le_bytes)
}

fn u32_at(buf: &[u8], pos: usize) -> ReadResult<u32> {
    bytes_at(buf, pos).map(u32::from_le_bytes)
}

/// Follows the unsigned forward offset stored at `pos`.
fn follow(buf: &[u8], pos: usize) -> ReadResult<usize> {
    let off = u32_at(buf, pos)? as usize;
    let target = pos
        .checked_add(off)
        .ok_or_else(|| format!("offset at {pos} overflows"))?;
    if target >= buf.len() {
        return Err(format!(
            "offset at {pos} points past the end of the file ({target} >= {})",
            buf.len()
        ));
    }
    Ok(target)
}

/// A scalar type stored little-endian in a table field or vector.
pub trait Scalar: Sized + Copy {
    /// Bytes per value.
    const SIZE: usize;
    /// Decodes one value from exactly `SIZE` bytes.
    fn decode(b: &[u8]) -> Self;
}

macro_rules! scalar {
    ($($t:ty),*) => {$(
        impl Scalar for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn decode(b: &[u8]) -> Self {
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(b);
                <$t>::from_le_bytes(a)
            }
        }
    )*};
}
scalar!(u8, i8, u16, i16, u32, i32, u64, i64, f32);

/// One table: its position and its vtable, checked to lie inside the buffer.
#[derive(Clone, Copy, Debug)]
pub struct Table<'a> {
    buf: &'a [u8],
    pos: usize,
    vtable: usize,
    vtable_len: usize,
    table_len: usize,
}

impl<'a> Table<'a> {
    /// The root table of a buffer (the offset in its first 4 bytes).
    pub fn root(buf: &'a [u8]) -> ReadResult<Table<'a>> {
        Table::at(buf, follow(buf, 0)?)
    }

    /// The table at `pos`.
    fn at(buf: &'a [u8], pos: usize) -> ReadResult<Table<'a>> {
        let soff = i32::from_le_bytes(bytes_at(buf, pos)?) as i64;
        let vtable = pos as i64 - soff;
        if vtable < 0 || vtable as usize >= buf.len() {
            return Err(format!(
                "the table at {pos} has its vtable outside the file"
            ));
        }
        let vtable = vtable as usize;
        let vtable_len = u16_at(buf, vtable)? as usize;
        let table_len = u16_at(buf, vtable + 2)? as usize;
        if vtable_len < 4 || vtable + vtable_len > buf.len() || pos + table_len > buf.len() {
            return Err(format!("the table at {pos} has a malformed vtable"));
        }
        Ok(Table {
            buf,
            pos,
            vtable,
            vtable_len,
            table_len,
        })
    }

    /// Where field `id` (its index in the schema, unions counting two) is stored, if present;
    /// `size` bytes of it must lie inside the table.
    fn field(&self, id: usize, size: usize) -> ReadResult<Option<usize>> {
        let slot = 4 + 2 * id;
        if slot + 2 > self.vtable_len {
            return Ok(None);
        }
        let off = u16_at(self.buf, self.vtable + slot)? as usize;
        if off == 0 {
            return Ok(None);
        }
        if off + size > self.table_len {
            return Err(format!(
                "field {id} of the table at {} lies outside the table",
                self.pos
            ));
        }
        Ok(Some(self.pos + off))
    }

    /// A scalar field, or `default` when absent.
    pub fn scalar<T: Scalar>(&self, id: usize, default: T) -> ReadResult<T> {
        Ok(match self.field(id, T::SIZE)? {
            Some(p) => T::decode(&self.buf[p..p + T::SIZE]),
            None => default,
        })
    }

    /// A boolean field, or `false` when absent.
    pub fn flag(&self, id: usize) -> ReadResult<bool> {
        Ok(self.scalar::<u8>(id, 0)? != 0)
    }

    /// A sub-table field (also a union's value), if present.
    pub fn table(&self, id: usize) -> ReadResult<Option<Table<'a>>> {
        match self.field(id, 4)? {
            Some(p) => Table::at(self.buf, follow(self.buf, p)?).map(Some),
            None => Ok(None),
        }
    }

    /// The start and length of a vector field of `elem`-byte elements, if present.
    fn vector(&self, id: usize, elem: usize) -> ReadResult<Option<(usize, usize)>> {
        let Some(p) = self.field(id, 4)? else {
            return Ok(None);
        };
        let at = follow(self.buf, p)?;
        let len = u32_at(self.buf, at)? as usize;
        let start = at + 4;
        let fits = len
            .checked_mul(elem)
            .and_then(|n| n.checked_add(start))
            .is_some_and(|end| end <= self.buf.len());
        if !fits {
            return Err(format!(
                "the vector at {at} ({len} elements of {elem} bytes) runs past the end of the file"
            ));
        }
        Ok(Some((start, len)))
    }

    /// A vector of scalars (empty when absent).
    pub fn scalars<T: Scalar>(&self, id: usize) -> ReadResult<Vec<T>> {
        Ok(match self.vector(id, T::SIZE)? {
            Some((start, len)) => (0..len)
                .map(|i| {
                    let p = start + i * T::SIZE;
                    T::decode(&self.buf[p..p + T::SIZE])
                })
                .collect(),
            None => Vec::new(),
        })
    }

    /// A vector of bytes, borrowed (empty when absent).
    pub fn bytes(&self, id: usize) -> ReadResult<&'a [u8]> {
        Ok(match self.vector(id, 1)? {
            Some((start, len)) => &self.buf[start..start + len],
            None => &[],
        })
    }

    /// A string field ("" when absent); invalid UTF-8 is replaced, as names are only shown.
    pub fn string(&self, id: usize) -> ReadResult<String> {
        Ok(String::from_utf8_lossy(self.bytes(id)?).into_owned())
    }

    /// A vector of tables (empty when absent).
    pub fn tables(&self, id: usize) -> ReadResult<Vec<Table<'a>>> {
        match self.vector(id, 4)? {
            Some((start, len)) => (0..len)
                .map(|i| Table::at(self.buf, follow(self.buf, start + 4 * i)?))
                .collect(),
            None => Ok(Vec::new()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A root table with one vtable: field 0 an i32 = 7, field 1 absent, field 2 a vector of two
    /// u16 (laid out by hand as a FlatBuffers builder would).
    fn sample() -> Vec<u8> {
        let mut b = Vec::new();
        b.extend(16u32.to_le_bytes()); // 0: root offset -> table at 16
        // 4: vtable: its length 10, table length 12, field 0 at +4, field 1 absent, field 2 at +8
        for v in [10u16, 12, 4, 0, 8] {
            b.extend(v.to_le_bytes());
        }
        b.extend([0, 0]); // 14: padding
        b.extend(12i32.to_le_bytes()); // 16: soffset: vtable at 16 - 12 = 4
        b.extend(7i32.to_le_bytes()); // 20: field 0
        b.extend(4u32.to_le_bytes()); // 24: field 2 -> vector at 28
        b.extend(2u32.to_le_bytes()); // 28: length
        b.extend(5u16.to_le_bytes());
        b.extend(9u16.to_le_bytes());
        b
    }

    #[test]
    fn reads_fields_defaults_and_vectors() {
        let buf = sample();
        let t = Table::root(&buf).unwrap();
        assert_eq!(t.scalar::<i32>(0, 0).unwrap(), 7);
        assert_eq!(t.scalar::<i32>(1, 42).unwrap(), 42);
        assert_eq!(t.scalars::<u16>(2).unwrap(), vec![5, 9]);
        assert!(t.table(9).unwrap().is_none());
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let buf = sample();
        for n in 0..buf.len() {
            let cut = &buf[..n];
            let read = Table::root(cut).and_then(|t| {
                t.scalar::<i32>(0, 0)?;
                t.scalars::<u16>(2)
            });
            assert!(read.is_err(), "{n} bytes read as {read:?}");
        }
    }

    #[test]
    fn a_vector_longer_than_the_file_is_refused() {
        let mut buf = sample();
        buf[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
        let t = Table::root(&buf).unwrap();
        assert!(t.scalars::<u16>(2).unwrap_err().contains("past the end"));
    }
}
