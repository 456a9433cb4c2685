//! `.npz` demonstrations: ptrank's layout and imitation's legacy layout.
//!
//! ptrank layout: `obs` `[T_total, ...obs_shape]` and `lengths` `[n_demos]` (integers summing to
//! `T_total`); optional `poses` `[T_total, k]`, `rewards` `[T_total]`, `actions`
//! `[T_total, ...]`. `rewards` and `actions` may instead hold one row per transition,
//! `T_total − n_demos` rows (each demonstration's `T − 1` steps, in order): the form a control
//! task's episodes take, `T` observations and `T − 1` actions.
//!
//! imitation's legacy layout (`imitation.data.types.save` before its HuggingFace format): `obs`
//! holds `len(acts_k) + 1` rows per trajectory, `acts` and `rews` one per transition, `indices`
//! the split points of `acts` (`n_demos − 1` of them). Pickled object arrays (`infos`) are never
//! read; integer `acts` (a discrete action space) are read as one column of indices.
//! [`write_imitation_npz`] writes this layout for imitation's `serialize.load`.

use std::fs::File;
use std::path::Path;

use ndarray::{Array1, Array2, ArrayD, Axis, IxDyn};
use ndarray_npy::{NpzReader, NpzWriter, ReadNpzError};

use super::atomic::write_file_atomically;
use crate::{Demonstrations, Error, Result, Trajectory};

type Npz = NpzReader<File>;

fn open(path: &Path) -> Result<Npz> {
    check_declared_sizes(path)?;
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    NpzReader::new(file).map_err(|e| Error::format(path, format!("not a readable .npz archive ({e})")))
}

/// The most bytes one array of an input `.npz` may declare: 32 GiB, or the value of the
/// environment variable `PTRANK_MAX_ARRAY_BYTES`.
pub fn max_array_bytes() -> u64 {
    std::env::var("PTRANK_MAX_ARRAY_BYTES").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(32 << 30)
}

/// deflate's largest compression ratio (a run of one byte): no entry decompresses to more than
/// this many times its stored size.
const DEFLATE_MAX_RATIO: u64 = 1032;

/// Reads every `.npy` header of the archive before any array is allocated, and refuses an
/// array whose declared shape needs more bytes than its entry can hold (its stored size, or
/// [`DEFLATE_MAX_RATIO`] times that when compressed) or than [`max_array_bytes`]: a 546-byte
/// file declaring 10¹² × 2 float64 is an error, not an 8 TB allocation.
fn check_declared_sizes(path: &Path) -> Result<()> {
    use std::io::Read;
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut zip =
        zip::ZipArchive::new(file).map_err(|e| Error::format(path, format!("not a readable .npz archive ({e})")))?;
    let limit = max_array_bytes();
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(|e| Error::format(path, format!("corrupt .npz archive ({e})")))?;
        let Some(key) = entry.name().strip_suffix(".npy").map(str::to_string) else { continue };
        let stored = entry.compressed_size();
        if stored > file_len {
            return Err(Error::format(
                path,
                format!("array `{key}` claims {stored} stored bytes in a {file_len}-byte file"),
            ));
        }
        let bound = match entry.compression() {
            zip::CompressionMethod::Stored => stored,
            _ => stored.saturating_mul(DEFLATE_MAX_RATIO),
        };
        let mut magic = [0u8; 8];
        if entry.read_exact(&mut magic).is_err() || &magic[..6] != b"\x93NUMPY" {
            continue; // not an npy entry: the reader reports it
        }
        let header_len = match magic[6] {
            1 => {
                let mut b = [0u8; 2];
                entry.read_exact(&mut b).map_err(|e| Error::format(path, format!("array `{key}`: {e}")))?;
                u64::from(u16::from_le_bytes(b))
            }
            _ => {
                let mut b = [0u8; 4];
                entry.read_exact(&mut b).map_err(|e| Error::format(path, format!("array `{key}`: {e}")))?;
                u64::from(u32::from_le_bytes(b))
            }
        };
        if header_len > 1 << 20 {
            return Err(Error::format(path, format!("array `{key}` has a {header_len}-byte header")));
        }
        let mut header = Vec::new();
        (&mut entry)
            .take(header_len)
            .read_to_end(&mut header)
            .map_err(|e| Error::format(path, format!("array `{key}`: {e}")))?;
        let header = String::from_utf8_lossy(&header);
        let Some((shape, item)) = declared(&header) else { continue }; // the reader reports it
        let need = shape.iter().try_fold(item, |acc, &d| acc.checked_mul(d));
        match need {
            Some(n) if n <= bound && n <= limit => {}
            Some(n) if n > limit => {
                return Err(Error::format(
                    path,
                    format!(
                        "array `{key}` declares shape {shape:?}, {n} bytes, over the limit of {limit} (set PTRANK_MAX_ARRAY_BYTES to raise it)"
                    ),
                ));
            }
            _ => {
                return Err(Error::format(
                    path,
                    format!(
                        "array `{key}` declares shape {shape:?}, more bytes than its {stored}-byte entry can hold: the file is corrupt"
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The shape and item size an npy header dict declares (`None` for an object array or a header
/// it cannot read).
fn declared(header: &str) -> Option<(Vec<u64>, u64)> {
    let after = |key: &str| header.find(key).map(|i| &header[i + key.len()..]);
    let descr = after("'descr':")?.trim_start();
    let quote = descr.chars().next()?;
    let descr = descr[quote.len_utf8()..].split(quote).next()?;
    let digits: String = descr.chars().skip_while(|c| !c.is_ascii_digit()).collect();
    if descr.contains('O') || digits.is_empty() {
        return None;
    }
    let item: u64 = digits.parse().ok()?;
    let shape = after("'shape':")?;
    let inner = shape.split_once('(')?.1.split_once(')')?.0;
    let dims = inner
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.trim_end_matches('L').parse().ok())
        .collect::<Option<Vec<u64>>>()?;
    Some((dims, item))
}

fn names(npz: &mut Npz, path: &Path) -> Result<Vec<String>> {
    npz.names().map_err(|e| Error::format(path, format!("corrupt .npz archive ({e})")))
}

/// Reads a float array in any of float32, float64 or uint8 (scaled to `[0, 1]`), or int64/int32
/// (discrete actions, as values) when `ints` is set.
fn read_float_or_ints(npz: &mut Npz, path: &Path, key: &str, ints: bool) -> Result<ArrayD<f32>> {
    let first = match npz.by_name::<_, IxDyn>(key) {
        Ok(a) => return Ok(a),
        Err(e) => e,
    };
    // An array of one of these dtypes that fails for another reason (truncated, misshapen) is
    // reported as that, not as a dtype problem.
    let other_dtype = |e: &ReadNpzError| matches!(e, ReadNpzError::Npy(ndarray_npy::ReadNpyError::WrongDescriptor(_)));
    match npz.by_name::<ndarray::OwnedRepr<f64>, IxDyn>(key) {
        Ok(a) => {
            if let Some(v) = a.iter().find(|v| v.is_finite() && v.abs() > f64::from(f32::MAX)) {
                return Err(Error::format(
                    path,
                    format!("array `{key}` holds {v:e}, outside float32's range (±3.4e38)"),
                ));
            }
            return Ok(a.mapv(|v| v as f32));
        }
        Err(e) if !other_dtype(&e) => return Err(npy_error(path, key, e, "float32, float64 or uint8")),
        Err(_) => {}
    }
    match npz.by_name::<ndarray::OwnedRepr<u8>, IxDyn>(key) {
        Ok(a) => return Ok(a.mapv(|v| f32::from(v) / 255.0)),
        Err(e) if !other_dtype(&e) => return Err(npy_error(path, key, e, "float32, float64 or uint8")),
        Err(_) => {}
    }
    if ints {
        if let Ok(a) = npz.by_name::<ndarray::OwnedRepr<i64>, IxDyn>(key) {
            return Ok(a.mapv(|v| v as f32));
        }
        if let Ok(a) = npz.by_name::<ndarray::OwnedRepr<i32>, IxDyn>(key) {
            return Ok(a.mapv(|v| v as f32));
        }
        return Err(npy_error(path, key, first, "float32, float64, uint8, int64 or int32"));
    }
    Err(npy_error(path, key, first, "float32, float64 or uint8"))
}

fn read_float(npz: &mut Npz, path: &Path, key: &str) -> Result<ArrayD<f32>> {
    read_float_or_ints(npz, path, key, false)
}

fn read_ints(npz: &mut Npz, path: &Path, key: &str) -> Result<Vec<i64>> {
    let first = match npz.by_name::<ndarray::OwnedRepr<i64>, ndarray::Ix1>(key) {
        Ok(a) => return Ok(a.to_vec()),
        Err(e) => e,
    };
    if let Ok(a) = npz.by_name::<ndarray::OwnedRepr<i32>, ndarray::Ix1>(key) {
        return Ok(a.iter().map(|&v| i64::from(v)).collect());
    }
    if let Ok(a) = npz.by_name::<ndarray::OwnedRepr<u64>, ndarray::Ix1>(key) {
        return a
            .iter()
            .map(|&v| i64::try_from(v).map_err(|_| Error::format(path, format!("`{key}` holds a value too large"))))
            .collect();
    }
    if let Ok(a) = npz.by_name::<ndarray::OwnedRepr<u32>, ndarray::Ix1>(key) {
        return Ok(a.iter().map(|&v| i64::from(v)).collect());
    }
    Err(npy_error(path, key, first, "a 1-D integer array"))
}

fn npy_error(path: &Path, key: &str, e: ReadNpzError, expected: &str) -> Error {
    use ndarray_npy::ReadNpyError as N;
    let detail = match &e {
        ReadNpzError::Npy(N::WrongDescriptor(d)) => format!("has dtype {d}, expected {expected}"),
        ReadNpzError::Npy(N::WrongNdim(want, got)) => {
            format!("has {got} dimensions, expected {}", want.map_or("any".into(), |w| w.to_string()))
        }
        ReadNpzError::Npy(N::MissingData) => "is truncated".into(),
        other => format!("cannot be read ({other})"),
    };
    Error::format(path, format!("array `{key}` {detail}"))
}

/// Reads either `.npz` layout, told apart by `lengths` (ptrank) or `indices` (imitation).
pub fn read_npz(path: &Path) -> Result<Demonstrations> {
    let mut npz = open(path)?;
    let keys = names(&mut npz, path)?;
    let has = |k: &str| keys.iter().any(|n| n == k);
    if !has("obs") {
        return Err(Error::format(
            path,
            "no `obs` array (expected ptrank's `obs` + `lengths`, or imitation's `obs` + `indices`)",
        ));
    }
    if has("lengths") {
        read_ptrank(&mut npz, path, &has)
    } else if has("indices") {
        read_imitation(&mut npz, path, &has)
    } else {
        Err(Error::format(
            path,
            "no `lengths` array: ptrank's .npz layout needs `lengths` (frames per demonstration) beside `obs`",
        ))
    }
}

fn flatten_rows(a: ArrayD<f32>, path: &Path, key: &str) -> Result<(Array2<f32>, Vec<usize>)> {
    let shape = a.shape().to_vec();
    if shape.is_empty() {
        return Err(Error::format(path, format!("`{key}` is a scalar; expected one row per frame")));
    }
    let rows = shape[0];
    let inner: Vec<usize> = if shape.len() == 1 { vec![1] } else { shape[1..].to_vec() };
    let dim: usize = inner.iter().product();
    let flat = a
        .as_standard_layout()
        .into_owned()
        .into_shape_with_order((rows, dim))
        .map_err(|e| Error::format(path, format!("`{key}`: {e}")))?;
    Ok((flat, inner))
}

fn split_lengths(lengths: &[i64], total: usize, path: &Path) -> Result<Vec<usize>> {
    let mut out = Vec::with_capacity(lengths.len());
    for (i, &l) in lengths.iter().enumerate() {
        if l < 0 {
            return Err(Error::format(path, format!("`lengths[{i}]` is negative ({l})")));
        }
        out.push(l as usize);
    }
    if out.is_empty() {
        return Err(Error::format(path, "`lengths` is empty: no demonstrations"));
    }
    match out.iter().try_fold(0usize, |acc, &l| acc.checked_add(l)) {
        Some(sum) if sum == total => {}
        Some(sum) => return Err(Error::format(path, format!("`lengths` sum to {sum} but `obs` has {total} rows"))),
        None => return Err(Error::format(path, format!("`lengths` sum to more than `obs`'s {total} rows"))),
    }
    Ok(out)
}

fn read_ptrank(npz: &mut Npz, path: &Path, has: &dyn Fn(&str) -> bool) -> Result<Demonstrations> {
    let (obs, shape) = flatten_rows(read_float(npz, path, "obs")?, path, "obs")?;
    let lengths = split_lengths(&read_ints(npz, path, "lengths")?, obs.nrows(), path)?;
    let total = obs.nrows();
    let steps = total.saturating_sub(lengths.len());
    // (array, one row per transition rather than per frame)
    let per_row = |npz: &mut Npz, key: &str, transitions: bool| -> Result<Option<(Array2<f32>, bool)>> {
        if !has(key) {
            return Ok(None);
        }
        let (a, _) = flatten_rows(read_float(npz, path, key)?, path, key)?;
        if a.nrows() == total {
            return Ok(Some((a, false)));
        }
        if transitions && a.nrows() == steps {
            return Ok(Some((a, true)));
        }
        let also = if transitions { format!(" (or {steps}, one per transition)") } else { String::new() };
        Err(Error::format(path, format!("`{key}` has {} rows but `obs` has {total}{also}", a.nrows())))
    };
    let poses = per_row(npz, "poses", false)?;
    let rewards = per_row(npz, "rewards", true)?;
    let actions = per_row(npz, "actions", true)?;
    let mut trajs = Vec::with_capacity(lengths.len());
    let (mut start, mut step) = (0, 0);
    for (i, &len) in lengths.iter().enumerate() {
        let rows = ndarray::s![start..start + len, ..];
        let part = |a: &Array2<f32>, per_step: bool| {
            if per_step { a.slice(ndarray::s![step..step + len - 1, ..]).to_owned() } else { a.slice(rows).to_owned() }
        };
        let label = |e: Error| Error::format(path, format!("demonstration {i}: {e}"));
        let mut t = Trajectory::new(obs.slice(rows).to_owned(), shape.clone()).map_err(label)?;
        if let Some((p, _)) = &poses {
            t = t.with_poses(p.slice(rows).mapv(f64::from)).map_err(label)?;
        }
        if let Some((r, per_step)) = &rewards {
            t = t.with_rewards(part(r, *per_step).column(0).mapv(f64::from)).map_err(label)?;
        }
        if let Some((a, per_step)) = &actions {
            t = t.with_actions(part(a, *per_step)).map_err(label)?;
        }
        trajs.push(t);
        start += len;
        step += len - 1;
    }
    Demonstrations::new(trajs).map_err(|e| e.in_file(path))
}

fn read_imitation(npz: &mut Npz, path: &Path, has: &dyn Fn(&str) -> bool) -> Result<Demonstrations> {
    let (obs, shape) = flatten_rows(read_float(npz, path, "obs")?, path, "obs")?;
    let indices = read_ints(npz, path, "indices")?;
    let n = indices.len() + 1;
    if obs.nrows() < n {
        return Err(Error::format(
            path,
            format!("`obs` has {} rows, fewer than the {n} trajectories `indices` implies", obs.nrows()),
        ));
    }
    // Transition counts per trajectory: obs holds one extra row per trajectory.
    let transitions = obs.nrows() - n;
    let mut bounds = Vec::with_capacity(n + 1);
    bounds.push(0usize);
    for (k, &ix) in indices.iter().enumerate() {
        if ix < 0 || ix as usize > transitions || (ix as usize) < bounds[k] {
            return Err(Error::format(path, format!("`indices[{k}]` = {ix} is out of order or out of range")));
        }
        bounds.push(ix as usize);
    }
    bounds.push(transitions);
    let acts = if has("acts") {
        Some(flatten_rows(read_float_or_ints(npz, path, "acts", true)?, path, "acts")?.0)
    } else {
        None
    };
    let rews = if has("rews") { Some(flatten_rows(read_float(npz, path, "rews")?, path, "rews")?.0) } else { None };
    for (key, a) in [("acts", &acts), ("rews", &rews)] {
        if let Some(a) = a
            && a.nrows() != transitions
        {
            return Err(Error::format(
                path,
                format!("`{key}` has {} rows but `obs` implies {transitions} transitions", a.nrows()),
            ));
        }
    }
    let mut trajs = Vec::with_capacity(n);
    for k in 0..n {
        let (a, b) = (bounds[k], bounds[k + 1]);
        let label = |e: Error| Error::format(path, format!("trajectory {k}: {e}"));
        let mut t =
            Trajectory::new(obs.slice(ndarray::s![a + k..b + k + 1, ..]).to_owned(), shape.clone()).map_err(label)?;
        if let Some(acts) = &acts {
            t = t.with_actions(acts.slice(ndarray::s![a..b, ..]).to_owned()).map_err(label)?;
        }
        if let Some(rews) = &rews {
            t = t.with_rewards(rews.slice(ndarray::s![a..b, ..]).column(0).mapv(f64::from)).map_err(label)?;
        }
        trajs.push(t);
    }
    Demonstrations::new(trajs).map_err(|e| e.in_file(path))
}

/// Each demonstration's actions and rewards, one per transition, as imitation's layouts store
/// them (both writers need every demonstration to have them, and one `terminal` flag each).
pub(crate) fn transitions<'a>(
    demos: &'a Demonstrations,
    terminal: &[bool],
) -> Result<Vec<(ndarray::ArrayView2<'a, f32>, ndarray::ArrayView1<'a, f64>)>> {
    let trajs = demos.trajectories();
    if terminal.len() != trajs.len() {
        return Err(Error::InvalidData(format!(
            "{} terminal flags for {} demonstrations",
            terminal.len(),
            trajs.len()
        )));
    }
    let mut out: Vec<(ndarray::ArrayView2<'a, f32>, ndarray::ArrayView1<'a, f64>)> = Vec::with_capacity(trajs.len());
    for (i, t) in trajs.iter().enumerate() {
        let steps = t.len() - 1;
        let (Some(a), Some(r)) = (t.actions(), t.rewards()) else {
            return Err(Error::InvalidData(format!("demonstration {i} has no actions or no rewards")));
        };
        if a.nrows() != steps || r.len() != steps {
            return Err(Error::InvalidData(format!(
                "demonstration {i} needs one action and reward per transition ({steps}), not {} and {}",
                a.nrows(),
                r.len()
            )));
        }
        if let Some((a0, _)) = out.first()
            && a.ncols() != a0.ncols()
        {
            return Err(Error::InvalidData(format!(
                "demonstration {i} has actions of width {} but demonstration 0 has {}",
                a.ncols(),
                a0.ncols()
            )));
        }
        out.push((a, r));
    }
    Ok(out)
}

/// Writes `demos` in ptrank's `.npz` layout (compressed), atomically. Optional arrays are written
/// when every demonstration has them with one row per frame (or, for rewards and actions, every
/// demonstration with one row per transition).
pub fn write_npz(path: &Path, demos: &Demonstrations) -> Result<()> {
    let trajs = demos.trajectories();
    let mut obs_shape = vec![demos.total_frames()];
    obs_shape.extend_from_slice(demos.obs_shape());
    let obs = demos
        .stacked_obs()
        .into_shape_with_order(IxDyn(&obs_shape))
        .map_err(|e| Error::InvalidData(format!("internal shape error: {e}")))?;
    let lengths: Array1<i64> = trajs.iter().map(|t| t.len() as i64).collect();
    let all_frames = |f: &dyn Fn(&Trajectory) -> Option<usize>| {
        trajs.iter().all(|t| f(t) == Some(t.len())) || trajs.iter().all(|t| f(t) == Some(t.len() - 1))
    };
    let all_poses = trajs.iter().all(|t| t.poses().map(|p| p.nrows()) == Some(t.len()));
    let write_err = |e: ndarray_npy::WriteNpzError| Error::format(path, format!("cannot write .npz: {e}"));
    write_file_atomically(path, |w| {
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut npz = NpzWriter::new_compressed(&mut buf);
            npz.add_array("obs", &obs).map_err(write_err)?;
            npz.add_array("lengths", &lengths).map_err(write_err)?;
            if all_poses {
                let views: Vec<_> = trajs.iter().filter_map(|t| t.poses()).collect();
                let poses = ndarray::concatenate(Axis(0), &views).map_err(|e| Error::InvalidData(e.to_string()))?;
                npz.add_array("poses", &poses).map_err(write_err)?;
            }
            if all_frames(&|t| t.rewards().map(|r| r.len())) {
                let views: Vec<_> = trajs.iter().filter_map(|t| t.rewards()).collect();
                let rewards = ndarray::concatenate(Axis(0), &views).map_err(|e| Error::InvalidData(e.to_string()))?;
                npz.add_array("rewards", &rewards).map_err(write_err)?;
            }
            if all_frames(&|t| t.actions().map(|a| a.nrows())) {
                let views: Vec<_> = trajs.iter().filter_map(|t| t.actions()).collect();
                let actions = ndarray::concatenate(Axis(0), &views).map_err(|e| Error::InvalidData(e.to_string()))?;
                npz.add_array("actions", &actions).map_err(write_err)?;
            }
            npz.finish().map_err(write_err)?;
        }
        w.write_all(buf.get_ref()).map_err(|e| Error::io(path, e))
    })
}

/// Writes `demos` in imitation's legacy `.npz` layout (uncompressed, atomically), which
/// `imitation.data.serialize.load` reads as `TrajectoryWithRew`s: `obs` (every frame, `T + 1`
/// per trajectory of `T` transitions), `acts` and `rews` (float32, one row per transition),
/// `indices` (int64 split points of `acts`), `terminal` (bool, one per trajectory) and `infos`
/// (an object array of empty dicts, one per transition, pickled as numpy stores object arrays,
/// so imitation's `rollout_stats` and the like can call `info.get(…)`). With `discrete`, `acts`
/// holds int64 indices (the argmax of each one-hot action row), as imitation stores a
/// `Discrete` space's actions.
///
/// Every demonstration needs actions and rewards with one row per transition, and `terminal`
/// one flag per demonstration (imitation's own rollouts mark every finished episode terminal,
/// time limits included).
pub fn write_imitation_npz(path: &Path, demos: &Demonstrations, terminal: &[bool], discrete: bool) -> Result<()> {
    use ndarray_npy::WriteNpyExt;
    let trajs = demos.trajectories();
    let mut acts = Vec::new();
    let mut rews = Vec::new();
    for (a, r) in transitions(demos, terminal)? {
        acts.push(a);
        rews.extend(r.iter().map(|&v| v as f32));
    }
    let obs = demos.stacked_obs();
    let acts = ndarray::concatenate(Axis(0), &acts).map_err(|e| Error::InvalidData(e.to_string()))?;
    let steps = acts.nrows();
    let mut indices = Vec::with_capacity(trajs.len().saturating_sub(1));
    let mut at = 0i64;
    for t in &trajs[..trajs.len() - 1] {
        at += (t.len() - 1) as i64;
        indices.push(at);
    }
    let npy_err = |e: ndarray_npy::WriteNpyError| Error::format(path, format!("cannot write .npz: {e}"));
    let mut entries: Vec<(&str, Vec<u8>)> = Vec::new();
    let mut put =
        |name: &'static str, write: &dyn Fn(&mut Vec<u8>) -> std::result::Result<(), ndarray_npy::WriteNpyError>| {
            let mut bytes = Vec::new();
            write(&mut bytes).map_err(npy_err)?;
            entries.push((name, bytes));
            Ok::<(), Error>(())
        };
    put("obs", &|b| obs.write_npy(b))?;
    if discrete {
        let idx: Array1<i64> = acts
            .rows()
            .into_iter()
            .map(|row| row.iter().enumerate().fold(0usize, |best, (j, &v)| if v > row[best] { j } else { best }) as i64)
            .collect();
        put("acts", &|b| idx.write_npy(b))?;
    } else {
        put("acts", &|b| acts.write_npy(b))?;
    }
    let rews = Array1::from(rews);
    put("rews", &|b| rews.write_npy(b))?;
    let indices = Array1::from(indices);
    put("indices", &|b| indices.write_npy(b))?;
    let terminal = Array1::from(terminal.to_vec());
    put("terminal", &|b| terminal.write_npy(b))?;
    entries.push(("infos", empty_dicts_npy(steps)));
    let zip_err = |e: zip::result::ZipError| Error::format(path, format!("cannot write .npz: {e}"));
    write_file_atomically(path, |w| {
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(true);
        for (name, bytes) in &entries {
            zip.start_file(format!("{name}.npy"), options).map_err(zip_err)?;
            std::io::Write::write_all(&mut zip, bytes).map_err(|e| Error::io(path, e))?;
        }
        let buf = zip.finish().map_err(zip_err)?;
        w.write_all(buf.get_ref()).map_err(|e| Error::io(path, e))
    })
}

/// A `.npy` of a 1-D object array of `n` empty dicts, as `np.save` writes one: the header with
/// `descr '|O'`, then a pickle (protocol 3, np.save's) of the array itself, so
/// `np.load(allow_pickle=True)` returns a NumPy object array of dicts (not a list). The array is
/// rebuilt by `numpy.core.multiarray._reconstruct`, the name every NumPy release unpickles (2.x
/// maps it to `numpy._core` without a warning). ptrank's reader skips such arrays.
fn empty_dicts_npy(n: usize) -> Vec<u8> {
    let dict = format!("{{'descr': '|O', 'fortran_order': False, 'shape': ({n},), }}");
    // magic (6) + version (2) + header length (2) + header, padded with spaces to a multiple of
    // 64 and ended by a newline.
    let unpadded = 10 + dict.len() + 1;
    let header = format!("{dict}{}\n", " ".repeat(unpadded.next_multiple_of(64) - unpadded));
    let mut out = Vec::with_capacity(10 + header.len() + 200 + n);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&object_array_pickle(n));
    out
}

/// Pickle opcodes (protocol 3) of `numpy.ndarray` of shape `(n,)`, dtype object, holding `n`
/// empty dicts: `_reconstruct(ndarray, (0,), b'b')`, then `__setstate__((1, (n,), dtype('O8'),
/// False, [{}, …]))`.
fn object_array_pickle(n: usize) -> Vec<u8> {
    let mut p = vec![0x80, 0x03]; // PROTO 3
    let unicode = |p: &mut Vec<u8>, s: &str| {
        p.push(b'X'); // BINUNICODE
        p.extend_from_slice(&(s.len() as u32).to_le_bytes());
        p.extend_from_slice(s.as_bytes());
    };
    let int = |p: &mut Vec<u8>, v: i64| {
        p.push(b'J'); // BININT (4 bytes); n of an npz entry fits: its header holds it too
        p.extend_from_slice(&(v as i32).to_le_bytes());
    };
    p.extend_from_slice(b"cnumpy.core.multiarray\n_reconstruct\n"); // GLOBAL
    p.extend_from_slice(b"cnumpy\nndarray\n");
    int(&mut p, 0);
    p.push(0x85); // TUPLE1
    p.extend_from_slice(&[b'C', 1, b'b']); // SHORT_BINBYTES b'b'
    p.push(0x87); // TUPLE3
    p.push(b'R'); // REDUCE
    p.push(b'('); // MARK: the state tuple
    int(&mut p, 1);
    int(&mut p, n as i64);
    p.push(0x85); // TUPLE1: the shape
    p.extend_from_slice(b"cnumpy\ndtype\n");
    unicode(&mut p, "O8");
    p.extend_from_slice(&[0x89, 0x88, 0x87, b'R']); // False, True, TUPLE3, REDUCE
    p.push(b'('); // the dtype's state: (3, '|', None, None, None, -1, -1, 63)
    int(&mut p, 3);
    unicode(&mut p, "|");
    p.extend_from_slice(b"NNN");
    int(&mut p, -1);
    int(&mut p, -1);
    int(&mut p, 63);
    p.extend_from_slice(b"tb"); // TUPLE, BUILD
    p.push(0x89); // NEWFALSE: not Fortran order
    p.push(b']'); // EMPTY_LIST
    if n > 0 {
        p.push(b'(');
        p.extend(std::iter::repeat_n(b'}', n));
        p.push(b'e'); // APPENDS
    }
    p.extend_from_slice(b"tb."); // TUPLE, BUILD, STOP
    p
}
