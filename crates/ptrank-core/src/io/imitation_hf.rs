//! imitation's current trajectory format: a HuggingFace `datasets` folder.
//!
//! `imitation.data.serialize.save` (imitation ≥ 1.0) writes `datasets.Dataset.save_to_disk`
//! output: `state.json` (the Arrow files, in order), `dataset_info.json` (the features) and one
//! or more Arrow IPC *stream* files, one row per trajectory with the fields `obs`
//! (`[T+1, *obs_shape]` as nested lists), `acts` (`[T, ...]`), `infos` (T jsonpickle strings),
//! `terminal` (bool) and, for trajectories with rewards, `rews` (`[T]`). The reader takes `obs`,
//! and `acts` and `rews` when present; the writer produces what `datasets.load_from_disk` and
//! imitation's `serialize.load` read back (features written as `Sequence`, which every
//! `datasets` release reads).
//!
//! Arrow is read with the `arrow-ipc` crate, never by hand; a folder is recognised by its
//! `state.json` beside `.arrow` files.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type, UInt8Type};
use arrow_array::{Array, ArrayRef, BooleanArray, Float32Array, Int64Array, ListArray, RecordBatch, StringArray};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{DataType, Field, Schema};
use ndarray::Array2;
use serde_json::{Value, json};

use super::atomic::write_dir_atomically;
use super::npz::max_array_bytes;
use crate::{Demonstrations, Error, Result, Trajectory};

/// `state.json`, the file that lists a saved dataset's Arrow files.
pub const STATE: &str = "state.json";
/// `dataset_info.json`, the features.
pub const INFO: &str = "dataset_info.json";
/// The one Arrow file the writer makes.
const DATA: &str = "data-00000-of-00001.arrow";

/// True when `dir` looks like a saved `datasets` folder (a `state.json` and an `.arrow` file).
pub fn is_dataset(dir: &Path) -> bool {
    dir.join(STATE).is_file()
        && std::fs::read_dir(dir).is_ok_and(|entries| {
            entries.flatten().any(|e| e.path().extension().is_some_and(|x| x.eq_ignore_ascii_case("arrow")))
        })
}

/// The Arrow files `state.json` lists, in order.
fn data_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let path = dir.join(STATE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let state: Value =
        serde_json::from_str(&text).map_err(|e| Error::format(&path, format!("not valid JSON ({e})")))?;
    let files = state
        .get("_data_files")
        .and_then(Value::as_array)
        .ok_or_else(|| Error::format(&path, "no `_data_files` list (not a saved `datasets` folder?)"))?;
    let mut out = Vec::with_capacity(files.len());
    for (i, f) in files.iter().enumerate() {
        let name = f
            .get("filename")
            .and_then(Value::as_str)
            .ok_or_else(|| Error::format(&path, format!("`_data_files[{i}]` has no `filename`")))?;
        // A name, not a path: nothing outside the folder is read.
        if name.is_empty() || name.contains('/') || name.contains('\\') || name == "." || name == ".." {
            return Err(Error::format(&path, format!("`_data_files[{i}]` = `{name}` is not a file name")));
        }
        out.push(dir.join(name));
    }
    if out.is_empty() {
        return Err(Error::format(&path, "`_data_files` is empty: no trajectories"));
    }
    Ok(out)
}

/// Reads the record batches of one Arrow stream file.
fn read_batches(path: &Path) -> Result<Vec<RecordBatch>> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::format(path, "is not a regular file"));
    }
    let limit = max_array_bytes();
    if meta.len() > limit {
        return Err(Error::format(
            path,
            format!("{} bytes, over the {limit}-byte limit (PTRANK_MAX_ARRAY_BYTES raises it)", meta.len()),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // arrow validates what it reads; a panic on a malformed file is still an error, not an abort.
    let read = std::panic::catch_unwind(|| -> std::result::Result<Vec<RecordBatch>, String> {
        let reader = arrow_ipc::reader::StreamReader::try_new(std::io::Cursor::new(&bytes[..]), None)
            .map_err(|e| e.to_string())?;
        reader.map(|b| b.map_err(|e| e.to_string())).collect()
    });
    match read {
        Ok(Ok(batches)) => Ok(batches),
        Ok(Err(e)) => Err(Error::format(path, format!("not a readable Arrow stream ({e})"))),
        Err(_) => Err(Error::format(path, "not a readable Arrow stream (malformed)")),
    }
}

/// The dense shape `[n, d1, d2, …]` of a (nested) list array and its leaf values, checking that
/// every list at one level has the same length (a ragged observation is refused).
fn dense(a: &ArrayRef, what: &str) -> std::result::Result<(Vec<usize>, ArrayRef), String> {
    fn level(offsets: &[usize], what: &str) -> std::result::Result<(usize, usize, usize), String> {
        let (first, last) = (offsets[0], offsets[offsets.len() - 1]);
        let width = if offsets.len() > 1 { offsets[1] - offsets[0] } else { 0 };
        if let Some(k) = offsets.windows(2).position(|w| w[1] - w[0] != width) {
            return Err(format!(
                "{what} is ragged: entry 0 has {width} values, entry {k} has {}",
                offsets[k + 1] - offsets[k]
            ));
        }
        Ok((width, first, last))
    }
    let mut shape = vec![a.len()];
    let mut cur = a.clone();
    loop {
        if cur.null_count() > 0 {
            return Err(format!("{what} holds missing (null) values"));
        }
        let (width, start, end, values) = match cur.data_type() {
            DataType::List(_) => {
                let l = cur.as_list::<i32>();
                let offsets: Vec<usize> = l.value_offsets().iter().map(|&o| o as usize).collect();
                let (w, s, e) = level(&offsets, what)?;
                (w, s, e, l.values().clone())
            }
            DataType::LargeList(_) => {
                let l = cur.as_list::<i64>();
                let offsets: Vec<usize> = l.value_offsets().iter().map(|&o| o as usize).collect();
                let (w, s, e) = level(&offsets, what)?;
                (w, s, e, l.values().clone())
            }
            DataType::FixedSizeList(_, w) => {
                let l = cur.as_fixed_size_list();
                let w = *w as usize;
                (w, 0, l.len() * w, l.values().clone())
            }
            _ => break,
        };
        if end > values.len() || start > end {
            return Err(format!("{what}: list offsets run past the values"));
        }
        shape.push(width);
        cur = values.slice(start, end - start);
    }
    Ok((shape, cur))
}

/// Leaf values as float32: float32 as is, float64 checked against float32's range, uint8 frames
/// scaled by 1/255 (as the other readers do), integers (discrete actions) as their values.
fn leaf_f32(a: &ArrayRef, what: &str, ints: bool) -> std::result::Result<Vec<f32>, String> {
    match a.data_type() {
        DataType::Float32 => Ok(a.as_primitive::<Float32Type>().values().to_vec()),
        DataType::Float64 => a
            .as_primitive::<Float64Type>()
            .values()
            .iter()
            .map(|&v| {
                let f = v as f32;
                if v.is_finite() && f.is_infinite() {
                    Err(format!("{what}: {v:e} is beyond float32's range"))
                } else {
                    Ok(f)
                }
            })
            .collect(),
        DataType::UInt8 if !ints => {
            Ok(a.as_primitive::<UInt8Type>().values().iter().map(|&v| f32::from(v) / 255.0).collect())
        }
        DataType::Int64 if ints => Ok(a.as_primitive::<Int64Type>().values().iter().map(|&v| v as f32).collect()),
        t => Err(format!(
            "{what} has values of type {t}, expected float32, float64{}",
            if ints { " or int64" } else { " or uint8 frames" }
        )),
    }
}

/// Row `i` of a list column as a dense `[rows, *inner]` table.
fn row(col: &ArrayRef, i: usize, what: &str, ints: bool) -> std::result::Result<(Vec<usize>, Array2<f32>), String> {
    let item = match col.data_type() {
        DataType::List(_) => col.as_list::<i32>().value(i),
        DataType::LargeList(_) => col.as_list::<i64>().value(i),
        DataType::FixedSizeList(..) => col.as_fixed_size_list().value(i),
        t => return Err(format!("{what} is of type {t}, expected a list per trajectory")),
    };
    let (shape, leaf) = dense(&item, what)?;
    let values = leaf_f32(&leaf, what, ints)?;
    let rows = shape[0];
    let inner: Vec<usize> = if shape.len() == 1 { vec![1] } else { shape[1..].to_vec() };
    let dim: usize = inner.iter().product();
    let table = Array2::from_shape_vec((rows, dim), values).map_err(|e| format!("{what}: {e}"))?;
    Ok((inner, table))
}

/// Reads an imitation `datasets` folder (every Arrow file `state.json` lists).
pub fn read_imitation_hf(dir: &Path) -> Result<Demonstrations> {
    let mut trajectories = Vec::new();
    for file in data_files(dir)? {
        for batch in read_batches(&file)? {
            let column = |name: &str| batch.column_by_name(name).cloned();
            let obs = column("obs").ok_or_else(|| {
                Error::format(&file, "no `obs` column (expected imitation's obs, acts, infos, terminal[, rews])")
            })?;
            let (acts, rews) = (column("acts"), column("rews"));
            for i in 0..batch.num_rows() {
                let k = trajectories.len();
                let label = |m: String| Error::format(&file, format!("trajectory {k}: {m}"));
                let (shape, table) = row(&obs, i, "obs", false).map_err(label)?;
                let mut t = Trajectory::new(table, shape).map_err(|e| label(e.to_string()))?;
                if let Some(a) = &acts {
                    let (_, a) = row(a, i, "acts", true).map_err(label)?;
                    t = t.with_actions(a).map_err(|e| label(e.to_string()))?;
                }
                if let Some(r) = &rews {
                    let (inner, r) = row(r, i, "rews", false).map_err(label)?;
                    if inner != [1] {
                        return Err(label(format!("rews holds {inner:?} values per step; expected one")));
                    }
                    t = t.with_rewards(r.column(0).mapv(f64::from)).map_err(|e| label(e.to_string()))?;
                }
                trajectories.push(t);
            }
        }
    }
    Demonstrations::new(trajectories).map_err(|e| e.in_file(dir))
}

/// `values` grouped into lists of `lengths` entries.
fn lists(values: ArrayRef, lengths: &[usize]) -> ArrayRef {
    let field = Arc::new(Field::new("item", values.data_type().clone(), true));
    Arc::new(ListArray::new(field, OffsetBuffer::from_lengths(lengths.iter().copied()), values, None))
}

/// `values` nested as `[outer][shape…]`: one list per entry of `outer`, then equal-width lists
/// for each axis of `shape`.
fn nested(values: Vec<f32>, outer: &[usize], shape: &[usize]) -> ArrayRef {
    let mut count = values.len();
    let mut array: ArrayRef = Arc::new(Float32Array::from(values));
    for &w in shape.iter().rev() {
        count /= w.max(1);
        array = lists(array, &vec![w; count]);
    }
    lists(array, outer)
}

/// The `datasets` feature of a float32 list nested `depth` deep.
fn feature(depth: usize, dtype: &str) -> Value {
    let mut f = json!({"dtype": dtype, "_type": "Value"});
    for _ in 0..depth {
        f = json!({"feature": f, "_type": "Sequence"});
    }
    f
}

/// Writes `demos` as imitation's `datasets` folder, atomically (the layout
/// `imitation.data.serialize.save` writes; `datasets.load_from_disk` and
/// `imitation.data.serialize.load` read it). Every demonstration needs one action and reward per
/// transition; `terminal` holds one flag per demonstration. With `discrete`, `acts` holds int64
/// indices (the argmax of each one-hot action row), as imitation stores a `Discrete` space's.
pub fn write_imitation_hf(dir: &Path, demos: &Demonstrations, terminal: &[bool], discrete: bool) -> Result<()> {
    let pairs = super::npz::transitions(demos, terminal)?;
    let shape = demos.obs_shape().to_vec();
    let mut obs = Vec::new();
    let mut acts = Vec::new();
    let mut rews = Vec::new();
    let (mut frames, mut steps) = (Vec::new(), Vec::new());
    let act_dim = pairs.first().map_or(0, |(a, _)| a.ncols());
    for (t, (a, r)) in demos.trajectories().iter().zip(&pairs) {
        obs.extend(t.obs().iter().copied());
        if discrete {
            acts.extend(a.rows().into_iter().map(|row| {
                row.iter().enumerate().fold(0usize, |best, (j, &v)| if v > row[best] { j } else { best }) as f32
            }));
        } else {
            acts.extend(a.iter().copied());
        }
        rews.extend(r.iter().map(|&v| v as f32));
        frames.push(t.len());
        steps.push(t.len() - 1);
    }
    let obs_depth = 1 + shape.len();
    let obs_col = nested(obs, &frames, &shape);
    let (acts_col, acts_feature) = if discrete {
        let ints: ArrayRef = Arc::new(Int64Array::from(acts.iter().map(|&v| v as i64).collect::<Vec<_>>()));
        (lists(ints, &steps), feature(1, "int64"))
    } else {
        (nested(acts, &steps, &[act_dim]), feature(2, "float32"))
    };
    let infos: ArrayRef = Arc::new(StringArray::from(vec!["{}"; steps.iter().sum()]));
    let infos_col = lists(infos, &steps);
    let terminal_col: ArrayRef = Arc::new(BooleanArray::from(terminal.to_vec()));
    let rews_col = lists(Arc::new(Float32Array::from(rews)), &steps);
    let features = json!({
        "obs": feature(obs_depth, "float32"),
        "acts": acts_feature,
        "infos": feature(1, "string"),
        "terminal": {"dtype": "bool", "_type": "Value"},
        "rews": feature(1, "float32"),
    });
    let columns =
        [("obs", obs_col), ("acts", acts_col), ("infos", infos_col), ("terminal", terminal_col), ("rews", rews_col)];
    let fields: Vec<Field> = columns.iter().map(|(n, c)| Field::new(*n, c.data_type().clone(), true)).collect();
    let metadata: std::collections::HashMap<String, String> =
        [("huggingface".to_string(), json!({"info": {"features": features}}).to_string())].into();
    let schema = Arc::new(Schema::new(fields).with_metadata(metadata));
    let arrow_err = |e: arrow_schema::ArrowError| Error::format(dir, format!("cannot write the Arrow file ({e})"));
    let batch =
        RecordBatch::try_new(schema.clone(), columns.into_iter().map(|(_, c)| c).collect()).map_err(arrow_err)?;
    let mut bytes = Vec::new();
    {
        let mut writer = arrow_ipc::writer::StreamWriter::try_new(&mut bytes, &schema).map_err(arrow_err)?;
        writer.write(&batch).map_err(arrow_err)?;
        writer.finish().map_err(arrow_err)?;
    }
    let info = json!({"citation": "", "description": "", "features": features, "homepage": "", "license": ""});
    let state = json!({
        "_data_files": [{"filename": DATA}],
        "_fingerprint": fingerprint(&bytes),
        "_format_columns": null,
        "_format_kwargs": {},
        "_format_type": null,
        "_output_all_columns": false,
        "_split": null,
    });
    let pretty = |v: &Value| serde_json::to_string_pretty(v).unwrap_or_default();
    write_dir_atomically(dir, |tmp| {
        for (name, content) in
            [(DATA, bytes.clone()), (INFO, pretty(&info).into_bytes()), (STATE, pretty(&state).into_bytes())]
        {
            std::fs::write(tmp.join(name), content).map_err(|e| Error::io(&tmp.join(name), e))?;
        }
        Ok(())
    })
}

/// A 16-hex-digit content hash (datasets' fingerprints have this form).
fn fingerprint(bytes: &[u8]) -> String {
    format!("{:016x}", crate::io::fnv1a64(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_lists_round_trip_through_dense() {
        let values: Vec<f32> = (0..3 * 3 * 4).map(|v| v as f32).collect();
        let col = nested(values.clone(), &[2, 1], &[3, 4]);
        let (shape, t) = row(&col, 0, "obs", false).expect("row 0");
        assert_eq!(shape, vec![3, 4]);
        assert_eq!(t.shape(), &[2, 12]);
        assert_eq!(t.iter().copied().collect::<Vec<_>>(), values[..24].to_vec());
        let (_, t) = row(&col, 1, "obs", false).expect("row 1");
        assert_eq!(t.iter().copied().collect::<Vec<_>>(), values[24..].to_vec());
        let scalar = nested(vec![1.0, 2.0, 3.0], &[3], &[1]);
        assert_eq!(row(&scalar, 0, "obs", false).expect("scalar").1.shape(), &[3, 1]);
    }

    #[test]
    fn ragged_lists_are_refused() {
        let inner = lists(Arc::new(Float32Array::from(vec![1.0, 2.0, 3.0])), &[2, 1]);
        let col = lists(inner, &[2]);
        let e = row(&col, 0, "obs", false).expect_err("ragged");
        assert!(e.contains("ragged"), "{e}");
    }
}
