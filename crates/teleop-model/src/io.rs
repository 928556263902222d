//! Loading and saving of the six-layer trunk: safetensors (ours and the
//! authors' copies) and PyTorch checkpoints (the authors' `.pt` files, a zip
//! holding a pickled `state_dict`, read by the `pytorch-reader` crate without
//! PyTorch).
//!
//! Keys are PyTorch's: `enc.{0,2,4,6,8,10}.{weight,bias}`, `F32`, weight shape `(out, in)`.
//! Files written here carry a `__metadata__` block ([`ModelMetadata`]) so that loading needs no
//! flags; files without it (the authors') are described by their shapes alone.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors};

use crate::config::{ControllerConfig, ModelMetadata, NetworkKind};
use crate::error::{Error, Result};
use crate::network::{Linear, Mlp, SEQUENTIAL_INDICES};

/// A trunk read from disk, with whatever metadata the file had.
#[derive(Debug, Clone)]
pub struct LoadedMlp {
    /// The weights.
    pub mlp: Mlp,
    /// Our metadata, if the file was written by this crate.
    pub metadata: Option<ModelMetadata>,
    /// The raw `__metadata__` map (empty if none).
    pub raw_metadata: HashMap<String, String>,
}

fn weight_key(i: usize) -> String {
    format!("enc.{i}.weight")
}
fn bias_key(i: usize) -> String {
    format!("enc.{i}.bias")
}

/// Named `F32` tensors of a weight file: safetensors, or a PyTorch
/// checkpoint.
pub(crate) enum TensorFile {
    /// A safetensors file's bytes.
    Safetensors { path: PathBuf, bytes: Vec<u8> },
    /// An open PyTorch checkpoint (and the unnamed temporary file holding
    /// its bytes, when it was read from bytes: the reader reads through it).
    PyTorch {
        path: PathBuf,
        reader: Box<pytorch_reader::PytorchReader>,
        _file: Option<fs::File>,
    },
}

impl TensorFile {
    /// Opens `path` by its extension (`.pt`, `.pth`: PyTorch; otherwise safetensors).
    pub(crate) fn open(path: &Path) -> Result<Self> {
        if is_pytorch_checkpoint(path) {
            return Self::pytorch(path, path, None);
        }
        let bytes = fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        SafeTensors::deserialize(&bytes).map_err(|source| Error::SafeTensors {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self::Safetensors {
            path: path.to_path_buf(),
            bytes,
        })
    }

    /// A PyTorch checkpoint read from `from` (the file, or the unnamed copy
    /// `file` of its bytes), named `path` in errors.
    fn pytorch(path: &Path, from: &Path, file: Option<std::fs::File>) -> Result<Self> {
        let reader = pytorch_reader::PytorchReader::new(from).map_err(|e| Error::Checkpoint {
            path: path.to_path_buf(),
            reading: "the file".into(),
            source: e.into(),
        })?;
        Ok(Self::PyTorch {
            path: path.to_path_buf(),
            reader: Box::new(reader),
            _file: file,
        })
    }

    /// [`Self::open`] of a file's bytes, already read; `path` names it in
    /// errors and its extension says the format.
    pub(crate) fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        if is_pytorch_checkpoint(path) {
            let (file, fd) = unnamed_copy(bytes, path)?;
            return Self::pytorch(path, &fd, Some(file));
        }
        SafeTensors::deserialize(bytes).map_err(|source| Error::SafeTensors {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self::Safetensors {
            path: path.to_path_buf(),
            bytes: bytes.to_vec(),
        })
    }

    /// The `F32` tensor `key`: its shape and values.
    pub(crate) fn read_f32(&self, key: &str) -> Result<(Vec<usize>, Vec<f32>)> {
        match self {
            TensorFile::Safetensors { path, bytes } => {
                let tensors =
                    SafeTensors::deserialize(bytes).map_err(|source| Error::SafeTensors {
                        path: path.clone(),
                        source,
                    })?;
                read_f32(path, &tensors, key)
            }
            TensorFile::PyTorch { path, reader, .. } => read_pytorch_f32(path, reader, key),
        }
    }
}

/// The `F32` tensor `key` of a PyTorch checkpoint (native-endian bytes).
fn read_pytorch_f32(
    path: &Path,
    reader: &pytorch_reader::PytorchReader,
    key: &str,
) -> Result<(Vec<usize>, Vec<f32>)> {
    let t = reader.get(key).ok_or_else(|| Error::MissingTensor {
        path: path.to_path_buf(),
        key: key.to_string(),
    })?;
    if t.dtype() != pytorch_reader::DType::F32 {
        return Err(Error::WrongDtype {
            path: path.to_path_buf(),
            key: key.to_string(),
            expected: "F32",
            got: format!("{:?}", t.dtype()),
        });
    }
    let bytes = t.read().map_err(|e| Error::Checkpoint {
        path: path.to_path_buf(),
        reading: format!("tensor `{key}`"),
        source: e.into(),
    })?;
    let values = bytes
        .chunks_exact(4)
        .map(|c| f32::from_ne_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((t.shape().to_vec(), values))
}

/// Whether `path` names a PyTorch checkpoint (`.pt` or `.pth`).
pub fn is_pytorch_checkpoint(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("pt") || e.eq_ignore_ascii_case("pth"))
}

/// Reads a trunk from a safetensors file or, for `.pt`/`.pth`, a PyTorch
/// checkpoint, checking every key, dtype and shape.
///
/// With our metadata the shapes must match the recorded dimensions; without it the six
/// layers must chain (`in` of each = `out` of the previous, hidden layers square).
pub fn load_mlp(path: &Path) -> Result<LoadedMlp> {
    if is_pytorch_checkpoint(path) {
        return load_mlp_pytorch(path, path);
    }
    let bytes = fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    load_mlp_bytes(&bytes, path)
}

/// Reads a trunk from the PyTorch checkpoint at `file` (a `state_dict` saved
/// with `torch.save`, or one nested under `state_dict` / `model`); `path`
/// names it in errors (the server opens a checked descriptor's
/// `/proc/self/fd` path). The tensors' bytes are PyTorch's float32, so the
/// result equals the same weights' safetensors copy bit for bit.
pub fn load_mlp_pytorch(file: &Path, path: &Path) -> Result<LoadedMlp> {
    let open = |key: Option<&str>| {
        match key {
            None => pytorch_reader::PytorchReader::new(file),
            Some(k) => pytorch_reader::PytorchReader::with_top_level_key(file, k),
        }
        .map_err(|e| Error::Checkpoint {
            path: path.to_path_buf(),
            reading: key.map_or_else(|| "the file".into(), |k| format!("its `{k}` entry")),
            source: e.into(),
        })
    };
    let mut reader = open(None)?;
    // A training checkpoint nests the weights: `{"state_dict": {...}, "epoch": ...}`.
    if reader.get(&weight_key(0)).is_none()
        && let Some(k) = ["state_dict", "model"].into_iter().find(|k| {
            let prefix = format!("{k}.");
            reader.keys().iter().any(|n| n.starts_with(&prefix))
        })
    {
        reader = open(Some(k))?;
    }
    let read = |key: &str| read_pytorch_f32(path, &reader, key);
    Ok(LoadedMlp {
        mlp: build_mlp(path, None, &read)?,
        metadata: None,
        raw_metadata: HashMap::new(),
    })
}

/// `bytes` in an unnamed temporary file, and a path that opens it (the
/// checkpoint reader needs a file: what it parses is exactly what was read
/// and hashed). The path lives as long as the file.
fn unnamed_copy(bytes: &[u8], path: &Path) -> Result<(fs::File, PathBuf)> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = tempfile::tempfile().map_err(io)?;
    file.write_all(bytes).map_err(io)?;
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let fd = PathBuf::from(format!("/proc/self/fd/{}", file.as_raw_fd()));
        Ok((file, fd))
    }
    #[cfg(not(target_os = "linux"))]
    {
        // Without /proc: a named temporary file, left to the system's cleaning.
        let named = tempfile::NamedTempFile::new().map_err(io)?;
        std::fs::write(named.path(), bytes).map_err(io)?;
        let (_, p) = named.keep().map_err(|e| io(e.error))?;
        Ok((file, p))
    }
}

/// [`load_mlp_pytorch`] of a checkpoint's bytes, already read (through an
/// unnamed temporary file); `path` names it in errors.
pub fn load_mlp_pytorch_bytes(bytes: &[u8], path: &Path) -> Result<LoadedMlp> {
    let (_file, fd) = unnamed_copy(bytes, path)?;
    load_mlp_pytorch(&fd, path)
}

/// [`load_mlp`] of a safetensors file's bytes, already read; `path` names it in errors.
pub fn load_mlp_bytes(bytes: &[u8], path: &Path) -> Result<LoadedMlp> {
    let st_err = |source| Error::SafeTensors {
        path: path.to_path_buf(),
        source,
    };
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(st_err)?;
    let raw_metadata = header.metadata().clone().unwrap_or_default();
    let metadata = ModelMetadata::from_map(path, &raw_metadata)?;
    let tensors = SafeTensors::deserialize(bytes).map_err(st_err)?;
    let read = |key: &str| read_f32(path, &tensors, key);
    Ok(LoadedMlp {
        mlp: build_mlp(path, metadata.as_ref(), &read)?,
        metadata,
        raw_metadata,
    })
}

/// Reads one `F32` tensor by name: its shape and values.
type TensorReader<'a> = dyn Fn(&str) -> Result<(Vec<usize>, Vec<f32>)> + 'a;

/// The six layers, each read by `read` (shape, values) and checked against
/// `metadata`'s dimensions, or against the chain when there is none.
fn build_mlp(
    path: &Path,
    metadata: Option<&ModelMetadata>,
    read: &TensorReader<'_>,
) -> Result<Mlp> {
    let expected: Option<[(usize, usize); 6]> = metadata.map(|m| m.config.layer_shapes(m.kind));
    let mut layers = Vec::with_capacity(6);
    let mut prev_out: Option<usize> = None;
    let mut hidden: Option<usize> = None;
    for (l, &seq) in SEQUENTIAL_INDICES.iter().enumerate() {
        let wkey = weight_key(seq);
        let (wshape, weight) = read(&wkey)?;
        // Expected weight shape: from metadata, or from the chain with the free dims taken
        // from the file itself.
        let exp_w: Vec<usize> = match expected {
            Some(e) => vec![e[l].0, e[l].1],
            None => {
                let got_out = wshape.first().copied().unwrap_or(0);
                let got_in = wshape.get(1).copied().unwrap_or(0);
                let out = match l {
                    1 | 3 | 4 => hidden.unwrap_or(got_out),
                    _ => got_out,
                };
                vec![out, prev_out.unwrap_or(got_in)]
            }
        };
        if wshape != exp_w || exp_w.contains(&0) {
            return Err(Error::ShapeMismatch {
                path: path.to_path_buf(),
                key: wkey,
                expected: exp_w,
                got: wshape,
            });
        }
        let (out_dim, in_dim) = (exp_w[0], exp_w[1]);
        if l == 0 {
            hidden = Some(out_dim);
        }
        let bkey = bias_key(seq);
        let (bshape, bias) = read(&bkey)?;
        if bshape != [out_dim] {
            return Err(Error::ShapeMismatch {
                path: path.to_path_buf(),
                key: bkey,
                expected: vec![out_dim],
                got: bshape,
            });
        }
        layers.push(Linear::try_new(out_dim, in_dim, weight, bias)?);
        prev_out = Some(out_dim);
    }
    Mlp::try_new(layers)
}

fn read_f32(path: &Path, tensors: &SafeTensors<'_>, key: &str) -> Result<(Vec<usize>, Vec<f32>)> {
    let view = tensors.tensor(key).map_err(|_| Error::MissingTensor {
        path: path.to_path_buf(),
        key: key.to_string(),
    })?;
    if view.dtype() != Dtype::F32 {
        return Err(Error::WrongDtype {
            path: path.to_path_buf(),
            key: key.to_string(),
            expected: "F32",
            got: format!("{:?}", view.dtype()),
        });
    }
    let values = view
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((view.shape().to_vec(), values))
}

/// Infers the dimensions of a metadata-less file from its layer shapes.
///
/// The bottleneck is `k L` and the output `j A` for a network of `kind` (see
/// [`NetworkKind`]); `S = in - L`.
pub fn infer_config(path: &Path, mlp: &Mlp, kind: NetworkKind) -> Result<ControllerConfig> {
    let layers = mlp.layers();
    let (in0, hidden) = (layers[0].in_dim(), layers[0].out_dim());
    let (bottleneck, out) = (layers[2].out_dim(), layers[5].out_dim());
    let (bf, of) = (kind.bottleneck_factor(), kind.output_factor());
    let mismatch = |key: String, expected: Vec<usize>, got: Vec<usize>| Error::ShapeMismatch {
        path: path.to_path_buf(),
        key,
        expected,
        got,
    };
    if bottleneck % bf != 0 || bottleneck / bf >= in0 {
        let want = (bottleneck / bf).max(1) * bf;
        return Err(mismatch(
            weight_key(4),
            vec![want, hidden],
            vec![bottleneck, hidden],
        ));
    }
    if out % of != 0 {
        let want = (out / of).max(1) * of;
        return Err(mismatch(
            weight_key(10),
            vec![want, hidden],
            vec![out, hidden],
        ));
    }
    let input_dim = bottleneck / bf;
    ControllerConfig::try_new(in0 - input_dim, input_dim, hidden, out / of)
}

/// Writes a trunk and its metadata atomically: a temporary file in the same directory is
/// written, synced and then renamed over `path`.
///
/// The bytes depend only on the weights and the metadata (same model, same bytes), see
/// [`to_safetensors_bytes`].
pub fn save_mlp(path: &Path, mlp: &Mlp, metadata: &ModelMetadata) -> Result<()> {
    write_atomic(path, &to_safetensors_bytes(mlp, metadata))
}

/// Renders a trunk and its metadata as a safetensors file, deterministically.
///
/// Layout (the safetensors format): the header length `n` as a little-endian `u64`, then `n`
/// bytes of JSON `{"__metadata__": {..}, name: {"dtype", "shape", "data_offsets"}, ..}`
/// padded with spaces to a multiple of 8, then the raw little-endian `f32` data. Metadata
/// keys and tensor names are written in sorted order (tensors in the order the
/// `safetensors` crate uses: by name, all being `F32`), so two saves of the same model give
/// identical bytes; the `safetensors` crate's own writer takes the metadata from a
/// `HashMap` and so does not.
pub fn to_safetensors_bytes(mlp: &Mlp, metadata: &ModelMetadata) -> Vec<u8> {
    let mut tensors: Vec<(String, Vec<usize>, &[f32])> = Vec::with_capacity(12);
    for (layer, &seq) in mlp.layers().iter().zip(&SEQUENTIAL_INDICES) {
        tensors.push((
            weight_key(seq),
            vec![layer.out_dim(), layer.in_dim()],
            layer.weight(),
        ));
        tensors.push((bias_key(seq), vec![layer.out_dim()], layer.bias()));
    }
    safetensors_bytes(tensors, &metadata.to_map().into_iter().collect())
}

/// Named `F32` tensors and metadata as a safetensors file, deterministically
/// (see [`to_safetensors_bytes`]).
pub(crate) fn safetensors_bytes(
    mut tensors: Vec<(String, Vec<usize>, &[f32])>,
    metadata: &BTreeMap<String, String>,
) -> Vec<u8> {
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let json_str = |s: &str| serde_json::Value::String(s.to_owned()).to_string();
    let mut header = String::from("{\"__metadata__\":{");
    for (i, (k, v)) in metadata.iter().enumerate() {
        if i > 0 {
            header.push(',');
        }
        header.push_str(&json_str(k));
        header.push(':');
        header.push_str(&json_str(v));
    }
    header.push('}');
    let mut offset = 0usize;
    for (name, shape, data) in &tensors {
        let end = offset + 4 * data.len();
        let shape: Vec<String> = shape.iter().map(usize::to_string).collect();
        header.push_str(&format!(
            ",{}:{{\"dtype\":\"F32\",\"shape\":[{}],\"data_offsets\":[{offset},{end}]}}",
            json_str(name),
            shape.join(",")
        ));
        offset = end;
    }
    header.push('}');
    let mut header = header.into_bytes();
    header.resize(header.len().next_multiple_of(8), b' ');

    let mut bytes = Vec::with_capacity(8 + header.len() + offset);
    bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&header);
    for (_, _, data) in &tensors {
        bytes.extend(data.iter().flat_map(|x| x.to_le_bytes()));
    }
    bytes
}

pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io_err = |p: &Path| {
        let p = p.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
        fs::rename(&tmp, path).map_err(io_err(path))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use safetensors::tensor::TensorView;

    fn to_bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// Metadata with enough entries that a `HashMap`'s iteration order varies between maps.
    fn busy_metadata() -> ModelMetadata {
        let mut meta = ModelMetadata::new(NetworkKind::Quantile, ControllerConfig::PAPER_7DOF);
        meta.seed = Some(9);
        meta.alpha = Some(0.1);
        meta.epochs = Some(20);
        for i in 0..20 {
            meta.extra
                .insert(format!("note_{i}"), format!("value \"{i}\"\n"));
        }
        meta
    }

    #[test]
    fn saving_twice_gives_identical_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let m = net(NetworkKind::Quantile);
        let meta = busy_metadata();
        let (a, b) = (
            dir.path().join("a.safetensors"),
            dir.path().join("b.safetensors"),
        );
        save_mlp(&a, &m, &meta).unwrap();
        save_mlp(&b, &m, &meta.clone()).unwrap();
        assert_eq!(fs::read(&a).unwrap(), fs::read(&b).unwrap());
        for _ in 0..10 {
            assert_eq!(to_safetensors_bytes(&m, &meta), fs::read(&a).unwrap());
        }
    }

    #[test]
    fn written_file_is_what_the_safetensors_crate_writes_up_to_key_order() {
        let m = net(NetworkKind::Gaussian);
        let meta = busy_metadata();
        let ours = to_safetensors_bytes(&m, &meta);
        // Readable by the safetensors crate, with every tensor and metadata entry intact.
        let st = SafeTensors::deserialize(&ours).unwrap();
        assert_eq!(st.len(), 12);
        let (n, header) = SafeTensors::read_metadata(&ours).unwrap();
        assert_eq!(n % 8, 0);
        let meta_map: HashMap<String, String> = meta.to_map();
        assert_eq!(header.metadata().as_ref(), Some(&meta_map));
        for (layer, &seq) in m.layers().iter().zip(&SEQUENTIAL_INDICES) {
            let w = st.tensor(&weight_key(seq)).unwrap();
            assert_eq!(w.dtype(), Dtype::F32);
            assert_eq!(w.shape(), [layer.out_dim(), layer.in_dim()]);
            assert_eq!(w.data(), to_bytes(layer.weight()));
            let b = st.tensor(&bias_key(seq)).unwrap();
            assert_eq!(b.shape(), [layer.out_dim()]);
            assert_eq!(b.data(), to_bytes(layer.bias()));
        }
        // The crate's own writer: same header length, same JSON (up to object key order),
        // same data section byte for byte.
        let raw = raw_tensors(&m);
        let views: Vec<_> = raw
            .iter()
            .map(|(k, d, s, b)| (k.to_string(), TensorView::new(*d, s.clone(), b).unwrap()))
            .collect();
        let theirs = safetensors::tensor::serialize(views, &Some(meta_map)).unwrap();
        assert_eq!(ours.len(), theirs.len());
        assert_eq!(ours[..8], theirs[..8]);
        let h = 8 + n;
        let json = |b: &[u8]| serde_json::from_slice::<serde_json::Value>(b).unwrap();
        assert_eq!(json(&ours[8..h]), json(&theirs[8..h]));
        assert_eq!(ours[h..], theirs[h..]);
        // Keys appear sorted in the header text.
        let text = std::str::from_utf8(&ours[8..h]).unwrap();
        let keys: Vec<String> = BTreeMap::from_iter(meta.to_map()).into_keys().collect();
        let pos: Vec<usize> = keys
            .iter()
            .map(|k| text.find(&format!("\"{k}\":")).unwrap())
            .collect();
        assert!(
            pos.windows(2).all(|w| w[0] < w[1]),
            "metadata keys not sorted"
        );
    }

    fn net(kind: NetworkKind) -> Mlp {
        Mlp::init(
            &ControllerConfig::PAPER_7DOF,
            kind,
            &mut ChaCha8Rng::seed_from_u64(3),
        )
    }

    /// Writes tensors without metadata, as the authors' files are.
    fn write_raw(path: &Path, tensors: &[(&str, Dtype, Vec<usize>, Vec<u8>)]) {
        let views: Vec<_> = tensors
            .iter()
            .map(|(k, d, s, b)| (k.to_string(), TensorView::new(*d, s.clone(), b).unwrap()))
            .collect();
        fs::write(path, safetensors::tensor::serialize(views, &None).unwrap()).unwrap();
    }

    fn raw_tensors(mlp: &Mlp) -> Vec<(&'static str, Dtype, Vec<usize>, Vec<u8>)> {
        const NAMES: [(&str, &str); 6] = [
            ("enc.0.weight", "enc.0.bias"),
            ("enc.2.weight", "enc.2.bias"),
            ("enc.4.weight", "enc.4.bias"),
            ("enc.6.weight", "enc.6.bias"),
            ("enc.8.weight", "enc.8.bias"),
            ("enc.10.weight", "enc.10.bias"),
        ];
        let mut v = Vec::new();
        for (l, (w, b)) in mlp.layers().iter().zip(NAMES) {
            v.push((
                w,
                Dtype::F32,
                vec![l.out_dim(), l.in_dim()],
                to_bytes(l.weight()),
            ));
            v.push((b, Dtype::F32, vec![l.out_dim()], to_bytes(l.bias())));
        }
        v
    }

    #[test]
    fn save_then_load_is_bit_identical_and_keeps_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.safetensors");
        let m = net(NetworkKind::Quantile);
        let mut meta = ModelMetadata::new(NetworkKind::Quantile, ControllerConfig::PAPER_7DOF);
        meta.seed = Some(9);
        save_mlp(&p, &m, &meta).unwrap();
        let back = load_mlp(&p).unwrap();
        assert_eq!(back.mlp, m);
        assert_eq!(back.metadata, Some(meta));
        // No temporary left behind.
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn metadata_less_file_is_inferred_from_shapes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("raw.safetensors");
        let m = net(NetworkKind::Gaussian);
        write_raw(&p, &raw_tensors(&m));
        let back = load_mlp(&p).unwrap();
        assert!(back.metadata.is_none());
        assert_eq!(back.mlp, m);
        assert_eq!(
            infer_config(&p, &back.mlp, NetworkKind::Gaussian).unwrap(),
            ControllerConfig::PAPER_7DOF
        );
        // The same shapes do not describe a quantile net (bottleneck 12 = 3 * 4 but output 14 is not 3A).
        assert!(matches!(
            infer_config(&p, &back.mlp, NetworkKind::Quantile),
            Err(Error::ShapeMismatch { .. })
        ));
    }

    #[test]
    fn missing_key_wrong_dtype_and_bad_shape_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.safetensors");
        let m = net(NetworkKind::Quantile);

        let mut t = raw_tensors(&m);
        t.retain(|(k, ..)| *k != "enc.6.bias");
        write_raw(&p, &t);
        match load_mlp(&p) {
            Err(Error::MissingTensor { key, path }) => {
                assert_eq!(key, "enc.6.bias");
                assert_eq!(path, p);
            }
            other => panic!("unexpected {other:?}"),
        }

        let mut t = raw_tensors(&m);
        t[4].1 = Dtype::I32;
        write_raw(&p, &t);
        assert!(
            matches!(load_mlp(&p), Err(Error::WrongDtype { key, .. }) if key == "enc.4.weight")
        );

        let mut t = raw_tensors(&m);
        t[6] = (
            "enc.6.weight",
            Dtype::F32,
            vec![30, 5],
            vec![0u8; 30 * 5 * 4],
        );
        write_raw(&p, &t);
        match load_mlp(&p) {
            Err(Error::ShapeMismatch {
                key, expected, got, ..
            }) => {
                assert_eq!(key, "enc.6.weight");
                assert_eq!(expected, vec![30, 6]);
                assert_eq!(got, vec![30, 5]);
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn metadata_dimensions_are_enforced() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.safetensors");
        let m = net(NetworkKind::Quantile);
        // Claim GridWorld dimensions for 7-DoF weights.
        let meta = ModelMetadata::new(NetworkKind::Quantile, ControllerConfig::GRIDWORLD);
        save_mlp(&p, &m, &meta).unwrap();
        assert!(
            matches!(load_mlp(&p), Err(Error::ShapeMismatch { key, .. }) if key == "enc.0.weight")
        );
    }

    #[test]
    fn missing_file_is_an_io_error_naming_the_path() {
        let p = Path::new("/nonexistent/x.safetensors");
        assert!(matches!(load_mlp(p), Err(Error::Io { path, .. }) if path == p));
    }
}
