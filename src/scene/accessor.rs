//! glTF accessor decoding, written for gpurad instead of using the `gltf` crate's reader.
//!
//! Why our own: the crate's reader assumes the component types the core spec allows for each
//! attribute (f32 positions, for one), which KHR_mesh_quantization breaks, and it trusts the
//! JSON's offsets. This reader decodes every component type (normalized or not), honours
//! `byteStride` and the column padding of matrix types, zero-fills accessors without a
//! `bufferView`, applies sparse substitution, and bounds-checks every offset with checked
//! arithmetic, returning a one-line message that names the accessor or buffer view at fault.

use gltf::json::{
    self,
    accessor::{ComponentType, Type},
    validation::Checked,
};

/// Where the accessor reader gets resolved buffer bytes from. `buffer(i)` returns the bytes of
/// `buffers[i]`, exactly `byteLength` long (the loader refuses buffers with less data).
pub(crate) trait BufferSource {
    fn buffer(&self, index: usize) -> Result<&[u8], String>;
}

/// Accessors without a `bufferView` are zero-filled. They are not backed by file data, so their
/// size is capped to keep a tiny file from asking for gigabytes of zeros.
const MAX_ZERO_FILLED_COMPONENTS: u64 = 1 << 26;

/// Decoded accessor elements as `f32`, `components` values per element, element after element.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Floats {
    pub components: usize,
    pub values: Vec<f32>,
}

impl Floats {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.values.len().checked_div(self.components).unwrap_or(0)
    }

    /// Element `i` (empty slice when out of range).
    pub fn get(&self, i: usize) -> &[f32] {
        let start = i.saturating_mul(self.components);
        self.values
            .get(start..start.saturating_add(self.components))
            .unwrap_or(&[])
    }
}

/// The declared element count of `accessors[index]`, if that accessor exists.
pub(crate) fn count(root: &json::Root, index: usize) -> Option<u64> {
    root.accessors.get(index).map(|a| a.count.0)
}

/// Reads `accessors[index]` as floats. Integer components are converted to float; when the
/// accessor is `normalized` they are mapped to [0, 1] (unsigned) or [-1, 1] (signed) as the
/// glTF spec defines. This is what KHR_mesh_quantization positions, normals and UVs need.
pub(crate) fn read_f32(
    root: &json::Root,
    bufs: &dyn BufferSource,
    index: usize,
) -> Result<Floats, String> {
    let acc = accessor(root, index)?;
    let normalized = acc.normalized;
    let (components, values) = decode(root, bufs, index, |ct, b| component_f32(ct, b, normalized))?;
    Ok(Floats { components, values })
}

/// Reads `accessors[index]` as unsigned integers: a SCALAR accessor of u8, u16 or u32, which is
/// what primitive indices must be.
pub(crate) fn read_u32(
    root: &json::Root,
    bufs: &dyn BufferSource,
    index: usize,
) -> Result<Vec<u32>, String> {
    let acc = accessor(root, index)?;
    let ct = component_type(acc, index)?;
    if !matches!(
        ct,
        ComponentType::U8 | ComponentType::U16 | ComponentType::U32
    ) {
        return Err(format!(
            "accessors[{index}]: componentType {} is not an index type (UNSIGNED_BYTE, UNSIGNED_SHORT or UNSIGNED_INT)",
            component_name(ct)
        ));
    }
    let (components, values) = decode(root, bufs, index, component_u32)?;
    if components != 1 {
        return Err(format!(
            "accessors[{index}]: type must be SCALAR for indices"
        ));
    }
    Ok(values)
}

fn accessor(root: &json::Root, index: usize) -> Result<&json::Accessor, String> {
    root.accessors.get(index).ok_or_else(|| {
        format!(
            "accessors[{index}] does not exist (the file has {})",
            root.accessors.len()
        )
    })
}

fn component_type(acc: &json::Accessor, index: usize) -> Result<ComponentType, String> {
    match acc.component_type {
        Checked::Valid(ct) => Ok(ct.0),
        Checked::Invalid => Err(format!(
            "accessors[{index}].componentType is not a valid value"
        )),
    }
}

pub(crate) fn component_name(ct: ComponentType) -> &'static str {
    match ct {
        ComponentType::I8 => "BYTE",
        ComponentType::U8 => "UNSIGNED_BYTE",
        ComponentType::I16 => "SHORT",
        ComponentType::U16 => "UNSIGNED_SHORT",
        ComponentType::U32 => "UNSIGNED_INT",
        ComponentType::F32 => "FLOAT",
    }
}

/// Byte layout of one accessor element.
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    /// Bytes of one component.
    component_size: usize,
    /// Byte offset of each component inside the element.
    offsets: Vec<usize>,
    /// Bytes one element occupies (without stride padding).
    element_size: usize,
}

/// The layout of `ty` with components of `ct`. Matrix columns start on 4-byte boundaries
/// (glTF 2.0 "Data Alignment"), which pads MAT2 of 1-byte and MAT3 of 1- and 2-byte components.
fn layout(ty: Type, ct: ComponentType) -> Layout {
    let size = ct.size();
    let (columns, rows, is_matrix) = match ty {
        Type::Scalar => (1, 1, false),
        Type::Vec2 => (1, 2, false),
        Type::Vec3 => (1, 3, false),
        Type::Vec4 => (1, 4, false),
        Type::Mat2 => (2, 2, true),
        Type::Mat3 => (3, 3, true),
        Type::Mat4 => (4, 4, true),
    };
    let column_bytes = rows * size;
    let column_stride = if is_matrix {
        column_bytes.div_ceil(4) * 4
    } else {
        column_bytes
    };
    let offsets = (0..columns)
        .flat_map(|c| (0..rows).map(move |r| c * column_stride + r * size))
        .collect();
    Layout {
        component_size: size,
        offsets,
        element_size: column_stride * columns,
    }
}

/// Decodes every component of `accessors[index]` with `convert`, applying sparse substitution.
/// Returns (components per element, values).
fn decode<T: Copy + Default>(
    root: &json::Root,
    bufs: &dyn BufferSource,
    index: usize,
    convert: impl Fn(ComponentType, &[u8]) -> Option<T>,
) -> Result<(usize, Vec<T>), String> {
    let acc = accessor(root, index)?;
    let ct = component_type(acc, index)?;
    let ty = match acc.type_ {
        Checked::Valid(ty) => ty,
        Checked::Invalid => return Err(format!("accessors[{index}].type is not a valid value")),
    };
    let lay = layout(ty, ct);
    let ncomp = lay.offsets.len();
    let count = acc.count.0;
    let total = count
        .checked_mul(ncomp as u64)
        .and_then(|t| usize::try_from(t).ok())
        .ok_or_else(|| format!("accessors[{index}]: count {count} is too large"))?;

    let mut out: Vec<T> = match acc.buffer_view {
        Some(view_index) => {
            let view_index = view_index.value();
            let (bytes, stride) = view_bytes(root, bufs, view_index)?;
            let stride = stride.unwrap_or(lay.element_size);
            if stride < lay.element_size {
                return Err(format!(
                    "accessors[{index}]: bufferViews[{view_index}].byteStride {stride} is smaller than the {}-byte element",
                    lay.element_size
                ));
            }
            let offset = acc.byte_offset.map_or(0, |o| o.0);
            check_range(offset, count, stride, lay.element_size, bytes.len()).map_err(|needed| {
                format!(
                    "accessors[{index}]: byteOffset {offset} + {count} elements of {} bytes (stride {stride}) needs {needed} bytes, more than bufferViews[{view_index}] byteLength {}",
                    lay.element_size,
                    bytes.len()
                )
            })?;
            // `check_range` proved offset + stride*(count-1) + element_size <= bytes.len(), which
            // fits in usize because bytes.len() does; so `total` components are backed by data.
            let offset = offset as usize;
            let mut out = Vec::with_capacity(total);
            for e in 0..count as usize {
                let base = offset + e * stride;
                for &c in &lay.offsets {
                    let v = bytes
                        .get(base + c..base + c + lay.component_size)
                        .and_then(|b| convert(ct, b))
                        .ok_or_else(|| format!("accessors[{index}]: element {e} out of bounds"))?;
                    out.push(v);
                }
            }
            out
        }
        None => {
            if total as u64 > MAX_ZERO_FILLED_COMPONENTS {
                return Err(format!(
                    "accessors[{index}]: {count} elements without a bufferView is too many to zero-fill (gpurad's limit is {MAX_ZERO_FILLED_COMPONENTS} components)"
                ));
            }
            vec![T::default(); total]
        }
    };

    if let Some(sparse) = &acc.sparse {
        apply_sparse(
            root, bufs, index, sparse, &lay, ct, count, &mut out, &convert,
        )?;
    }
    Ok((ncomp, out))
}

/// Checks that `count` elements of `element_size` bytes, `stride` apart from `offset`, fit in
/// `available` bytes. Err carries the bytes needed (saturated) for the message.
fn check_range(
    offset: u64,
    count: u64,
    stride: usize,
    element_size: usize,
    available: usize,
) -> Result<(), u64> {
    if count == 0 {
        return if offset <= available as u64 {
            Ok(())
        } else {
            Err(offset)
        };
    }
    let needed = (count - 1)
        .checked_mul(stride as u64)
        .and_then(|v| v.checked_add(element_size as u64))
        .and_then(|v| v.checked_add(offset));
    match needed {
        Some(n) if n <= available as u64 => Ok(()),
        Some(n) => Err(n),
        None => Err(u64::MAX),
    }
}

/// The bytes of `bufferViews[view_index]` and its byteStride.
pub(crate) fn view_bytes<'b>(
    root: &json::Root,
    bufs: &'b dyn BufferSource,
    view_index: usize,
) -> Result<(&'b [u8], Option<usize>), String> {
    let view = root.buffer_views.get(view_index).ok_or_else(|| {
        format!(
            "bufferViews[{view_index}] does not exist (the file has {})",
            root.buffer_views.len()
        )
    })?;
    let buffer_index = view.buffer.value();
    let data = bufs.buffer(buffer_index)?;
    let offset = view.byte_offset.map_or(0, |o| o.0);
    let length = view.byte_length.0;
    let slice = offset
        .checked_add(length)
        .filter(|&end| end <= data.len() as u64)
        .and_then(|end| data.get(offset as usize..end as usize))
        .ok_or_else(|| {
            format!(
                "bufferViews[{view_index}]: byteOffset {offset} + byteLength {length} exceeds buffers[{buffer_index}] byteLength {}",
                data.len()
            )
        })?;
    Ok((slice, view.byte_stride.map(|s| s.0)))
}

#[allow(clippy::too_many_arguments)] // internal helper: all of these describe one accessor
fn apply_sparse<T: Copy>(
    root: &json::Root,
    bufs: &dyn BufferSource,
    index: usize,
    sparse: &json::accessor::sparse::Sparse,
    lay: &Layout,
    ct: ComponentType,
    count: u64,
    out: &mut [T],
    convert: &impl Fn(ComponentType, &[u8]) -> Option<T>,
) -> Result<(), String> {
    let n = sparse.count.0;
    if n > count {
        return Err(format!(
            "accessors[{index}].sparse.count {n} exceeds the accessor count {count}"
        ));
    }
    let index_ct = match sparse.indices.component_type {
        Checked::Valid(c) => c.0,
        Checked::Invalid => {
            return Err(format!(
                "accessors[{index}].sparse.indices.componentType is not a valid value"
            ));
        }
    };
    let index_size = index_ct.size();

    // Sparse indices and values are tightly packed; byteStride does not apply to them.
    let iv = sparse.indices.buffer_view.value();
    let (ibytes, _) = view_bytes(root, bufs, iv)?;
    let ioff = sparse.indices.byte_offset.0;
    check_range(ioff, n, index_size, index_size, ibytes.len()).map_err(|needed| {
        format!(
            "accessors[{index}].sparse.indices: byteOffset {ioff} + {n} indices of {index_size} bytes needs {needed} bytes, more than bufferViews[{iv}] byteLength {}",
            ibytes.len()
        )
    })?;
    let vv = sparse.values.buffer_view.value();
    let (vbytes, _) = view_bytes(root, bufs, vv)?;
    let voff = sparse.values.byte_offset.0;
    check_range(voff, n, lay.element_size, lay.element_size, vbytes.len()).map_err(|needed| {
        format!(
            "accessors[{index}].sparse.values: byteOffset {voff} + {n} elements of {} bytes needs {needed} bytes, more than bufferViews[{vv}] byteLength {}",
            lay.element_size,
            vbytes.len()
        )
    })?;

    let (ioff, voff) = (ioff as usize, voff as usize);
    let ncomp = lay.offsets.len();
    for k in 0..n as usize {
        let at = ioff + k * index_size;
        let target = ibytes
            .get(at..at + index_size)
            .and_then(|b| component_u32(index_ct, b))
            .ok_or_else(|| format!("accessors[{index}].sparse.indices: entry {k} out of bounds"))?;
        if u64::from(target) >= count {
            return Err(format!(
                "accessors[{index}].sparse.indices[{k}] = {target} is out of range for count {count}"
            ));
        }
        let base = voff + k * lay.element_size;
        for (c, &co) in lay.offsets.iter().enumerate() {
            let v = vbytes
                .get(base + co..base + co + lay.component_size)
                .and_then(|b| convert(ct, b))
                .ok_or_else(|| {
                    format!("accessors[{index}].sparse.values: entry {k} out of bounds")
                })?;
            let slot = (target as usize)
                .checked_mul(ncomp)
                .and_then(|s| s.checked_add(c))
                .and_then(|s| out.get_mut(s))
                .ok_or_else(|| format!("accessors[{index}].sparse.indices[{k}] out of range"))?;
            *slot = v;
        }
    }
    Ok(())
}

/// One little-endian component as f32, normalized per glTF 2.0 section 3.11 when asked.
fn component_f32(ct: ComponentType, b: &[u8], normalized: bool) -> Option<f32> {
    Some(match ct {
        ComponentType::I8 => {
            let v = i8::from_le_bytes(b.try_into().ok()?) as f32;
            if normalized { (v / 127.0).max(-1.0) } else { v }
        }
        ComponentType::U8 => {
            let v = u8::from_le_bytes(b.try_into().ok()?) as f32;
            if normalized { v / 255.0 } else { v }
        }
        ComponentType::I16 => {
            let v = i16::from_le_bytes(b.try_into().ok()?) as f32;
            if normalized {
                (v / 32767.0).max(-1.0)
            } else {
                v
            }
        }
        ComponentType::U16 => {
            let v = u16::from_le_bytes(b.try_into().ok()?) as f32;
            if normalized { v / 65535.0 } else { v }
        }
        ComponentType::U32 => {
            // Not a legal normalized type in glTF, but decode it the obvious way.
            let v = u32::from_le_bytes(b.try_into().ok()?) as f64;
            (if normalized { v / u32::MAX as f64 } else { v }) as f32
        }
        // `normalized` is meaningless (and invalid) for floats: ignore it.
        ComponentType::F32 => f32::from_le_bytes(b.try_into().ok()?),
    })
}

/// One little-endian unsigned integer component (None for signed or float types).
fn component_u32(ct: ComponentType, b: &[u8]) -> Option<u32> {
    match ct {
        ComponentType::U8 => Some(u32::from(u8::from_le_bytes(b.try_into().ok()?))),
        ComponentType::U16 => Some(u32::from(u16::from_le_bytes(b.try_into().ok()?))),
        ComponentType::U32 => Some(u32::from_le_bytes(b.try_into().ok()?)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Bufs(Vec<Vec<u8>>);
    impl BufferSource for Bufs {
        fn buffer(&self, index: usize) -> Result<&[u8], String> {
            self.0
                .get(index)
                .map(|v| v.as_slice())
                .ok_or_else(|| format!("no buffer {index}"))
        }
    }

    fn root(json: &str) -> json::Root {
        json::Root::from_str(json).expect("test JSON parses")
    }

    fn doc(accessors: &str, views: &str, buffer_len: usize) -> json::Root {
        root(&format!(
            r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":{buffer_len}}}],
                "bufferViews":[{views}],"accessors":[{accessors}]}}"#
        ))
    }

    fn f32_bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|f| f.to_le_bytes()).collect()
    }

    #[test]
    fn tight_vec3_floats() {
        let data = f32_bytes(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let r = doc(
            r#"{"bufferView":0,"componentType":5126,"count":2,"type":"VEC3"}"#,
            r#"{"buffer":0,"byteLength":24}"#,
            24,
        );
        let f = read_f32(&r, &Bufs(vec![data]), 0).unwrap();
        assert_eq!(f.components, 3);
        assert_eq!(f.len(), 2);
        assert_eq!(f.get(1), &[4.0, 5.0, 6.0]);
    }

    #[test]
    fn interleaved_stride_and_offsets() {
        // Two interleaved attributes: vec3 position (12 bytes) then vec2 uv (8), stride 20.
        let mut data = Vec::new();
        for i in 0..3 {
            let i = i as f32;
            data.extend(f32_bytes(&[i, i + 0.5, i + 0.25, 10.0 + i, 20.0 + i]));
        }
        let r = doc(
            r#"{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"},
               {"bufferView":0,"byteOffset":12,"componentType":5126,"count":3,"type":"VEC2"}"#,
            r#"{"buffer":0,"byteLength":60,"byteStride":20}"#,
            60,
        );
        let b = Bufs(vec![data]);
        let pos = read_f32(&r, &b, 0).unwrap();
        let uv = read_f32(&r, &b, 1).unwrap();
        assert_eq!(pos.get(2), &[2.0, 2.5, 2.25]);
        assert_eq!(uv.get(0), &[10.0, 20.0]);
        assert_eq!(uv.get(2), &[12.0, 22.0]);
    }

    #[test]
    fn stride_overrun_is_reported() {
        let r = doc(
            r#"{"bufferView":0,"byteOffset":12,"componentType":5126,"count":3,"type":"VEC2"}"#,
            r#"{"buffer":0,"byteLength":56,"byteStride":20}"#,
            56,
        );
        let err = read_f32(&r, &Bufs(vec![vec![0; 56]]), 0).unwrap_err();
        assert!(
            err.contains("accessors[0]") && err.contains("bufferViews[0]"),
            "{err}"
        );
    }

    #[test]
    fn view_past_buffer_is_reported() {
        let r = doc(
            r#"{"bufferView":0,"componentType":5121,"count":4,"type":"SCALAR"}"#,
            r#"{"buffer":0,"byteOffset":8,"byteLength":4}"#,
            10,
        );
        let err = read_u32(&r, &Bufs(vec![vec![0; 10]]), 0).unwrap_err();
        assert!(err.starts_with("bufferViews[0]"), "{err}");
    }

    #[test]
    fn huge_count_does_not_overflow() {
        let r = doc(
            r#"{"bufferView":0,"componentType":5126,"count":18446744073709551615,"type":"MAT4"}"#,
            r#"{"buffer":0,"byteLength":4}"#,
            4,
        );
        assert!(read_f32(&r, &Bufs(vec![vec![0; 4]]), 0).is_err());
    }

    #[test]
    fn normalized_integer_types() {
        // u8 255 -> 1, i8 -128 -> -1 (clamped), i8 127 -> 1, u16 65535 -> 1, i16 -32767 -> -1.
        let mut data = vec![255u8, 0, 0x80, 0x7f];
        data.extend(65535u16.to_le_bytes());
        data.extend((-32767i16).to_le_bytes());
        let r = doc(
            r#"{"bufferView":0,"componentType":5121,"normalized":true,"count":2,"type":"SCALAR"},
               {"bufferView":0,"byteOffset":2,"componentType":5120,"normalized":true,"count":2,"type":"SCALAR"},
               {"bufferView":0,"byteOffset":4,"componentType":5123,"normalized":true,"count":1,"type":"SCALAR"},
               {"bufferView":0,"byteOffset":6,"componentType":5122,"normalized":true,"count":1,"type":"SCALAR"},
               {"bufferView":0,"byteOffset":6,"componentType":5122,"count":1,"type":"SCALAR"}"#,
            r#"{"buffer":0,"byteLength":8}"#,
            8,
        );
        let b = Bufs(vec![data]);
        assert_eq!(read_f32(&r, &b, 0).unwrap().values, vec![1.0, 0.0]);
        assert_eq!(read_f32(&r, &b, 1).unwrap().values, vec![-1.0, 1.0]);
        assert_eq!(read_f32(&r, &b, 2).unwrap().values, vec![1.0]);
        assert_eq!(read_f32(&r, &b, 3).unwrap().values, vec![-1.0]);
        // Not normalized: the integer value itself (KHR_mesh_quantization).
        assert_eq!(read_f32(&r, &b, 4).unwrap().values, vec![-32767.0]);
    }

    #[test]
    fn quantized_vec3_i16_with_padding_stride() {
        // VEC3 of i16 is 6 bytes; vertex attributes pad the stride to 8.
        let mut data = Vec::new();
        for v in [[1i16, -2, 3], [4, 5, -6]] {
            for c in v {
                data.extend(c.to_le_bytes());
            }
            data.extend([0, 0]);
        }
        let r = doc(
            r#"{"bufferView":0,"componentType":5122,"count":2,"type":"VEC3"}"#,
            r#"{"buffer":0,"byteLength":16,"byteStride":8}"#,
            16,
        );
        let f = read_f32(&r, &Bufs(vec![data]), 0).unwrap();
        assert_eq!(f.values, vec![1.0, -2.0, 3.0, 4.0, 5.0, -6.0]);
    }

    #[test]
    fn index_types() {
        let mut data = vec![1u8, 2, 3, 0];
        data.extend([7u16, 65535].iter().flat_map(|v| v.to_le_bytes()));
        data.extend(70000u32.to_le_bytes());
        let r = doc(
            r#"{"bufferView":0,"componentType":5121,"count":3,"type":"SCALAR"},
               {"bufferView":0,"byteOffset":4,"componentType":5123,"count":2,"type":"SCALAR"},
               {"bufferView":0,"byteOffset":8,"componentType":5125,"count":1,"type":"SCALAR"},
               {"bufferView":0,"componentType":5126,"count":1,"type":"SCALAR"}"#,
            r#"{"buffer":0,"byteLength":12}"#,
            12,
        );
        let b = Bufs(vec![data]);
        assert_eq!(read_u32(&r, &b, 0).unwrap(), vec![1, 2, 3]);
        assert_eq!(read_u32(&r, &b, 1).unwrap(), vec![7, 65535]);
        assert_eq!(read_u32(&r, &b, 2).unwrap(), vec![70000]);
        assert!(
            read_u32(&r, &b, 3)
                .unwrap_err()
                .contains("not an index type")
        );
    }

    #[test]
    fn matrix_column_padding() {
        // MAT2 of u8: each 2-byte column is padded to 4 bytes.
        let data = vec![1u8, 2, 0, 0, 3, 4, 0, 0];
        let r = doc(
            r#"{"bufferView":0,"componentType":5121,"count":1,"type":"MAT2"}"#,
            r#"{"buffer":0,"byteLength":8}"#,
            8,
        );
        assert_eq!(
            read_f32(&r, &Bufs(vec![data]), 0).unwrap().values,
            vec![1.0, 2.0, 3.0, 4.0]
        );
        assert_eq!(layout(Type::Mat3, ComponentType::I16).element_size, 24);
        assert_eq!(layout(Type::Mat4, ComponentType::F32).element_size, 64);
    }

    #[test]
    fn sparse_over_dense_and_over_zeros() {
        // Dense: 4 scalars 0..3; sparse replaces elements 1 and 3 with 10 and 30.
        let mut data = f32_bytes(&[0.0, 1.0, 2.0, 3.0]); // 16 bytes, view 0
        data.extend([1u16, 3].iter().flat_map(|v| v.to_le_bytes())); // 4 bytes at 16, view 1
        data.extend(f32_bytes(&[10.0, 30.0])); // 8 bytes at 20, view 2
        let sparse = r#""sparse":{"count":2,"indices":{"bufferView":1,"componentType":5123},
                        "values":{"bufferView":2}}"#;
        let r = doc(
            &format!(
                r#"{{"bufferView":0,"componentType":5126,"count":4,"type":"SCALAR",{sparse}}},
                   {{"componentType":5126,"count":4,"type":"SCALAR",{sparse}}}"#
            ),
            r#"{"buffer":0,"byteLength":16},{"buffer":0,"byteOffset":16,"byteLength":4},
               {"buffer":0,"byteOffset":20,"byteLength":8}"#,
            28,
        );
        let b = Bufs(vec![data]);
        assert_eq!(
            read_f32(&r, &b, 0).unwrap().values,
            vec![0.0, 10.0, 2.0, 30.0]
        );
        assert_eq!(
            read_f32(&r, &b, 1).unwrap().values,
            vec![0.0, 10.0, 0.0, 30.0]
        );
    }

    #[test]
    fn sparse_index_out_of_range() {
        let mut data = 9u16.to_le_bytes().to_vec();
        data.extend([0, 0]);
        data.extend(f32_bytes(&[5.0]));
        let r = doc(
            r#"{"componentType":5126,"count":4,"type":"SCALAR","sparse":{"count":1,
                "indices":{"bufferView":0,"componentType":5123},"values":{"bufferView":1}}}"#,
            r#"{"buffer":0,"byteLength":2},{"buffer":0,"byteOffset":4,"byteLength":4}"#,
            8,
        );
        let err = read_f32(&r, &Bufs(vec![data]), 0).unwrap_err();
        assert!(err.contains("sparse.indices[0] = 9"), "{err}");
    }

    #[test]
    fn zero_fill_bomb_refused() {
        let r = doc(
            r#"{"componentType":5126,"count":4000000000,"type":"VEC4"}"#,
            r#"{"buffer":0,"byteLength":4}"#,
            4,
        );
        assert!(
            read_f32(&r, &Bufs(vec![vec![0; 4]]), 0)
                .unwrap_err()
                .contains("zero-fill")
        );
    }
}
