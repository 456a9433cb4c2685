//! Hostile input files are clear errors, never aborts, hangs or huge allocations.

#![allow(clippy::unwrap_used)]

use std::io::Write;
use std::path::Path;

use ptrank_core::io::{ReadOptions, read_demonstrations};

/// One `.npy` entry: a version-1.0 header declaring `descr` and `shape`, then `data`.
fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(data);
    out
}

fn npz(path: &Path, entries: &[(&str, Vec<u8>)]) {
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (name, bytes) in entries {
        zip.start_file(format!("{name}.npy"), opts).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
}

fn err(path: &Path) -> String {
    read_demonstrations(path, &ReadOptions::default()).unwrap_err().to_string()
}

#[test]
fn a_shape_larger_than_the_file_is_refused_before_any_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bomb.npz");
    let lengths: Vec<u8> = 2i64.to_le_bytes().to_vec();
    npz(&path, &[("obs", npy("<f8", "(1000000000000, 2)", &[0; 64])), ("lengths", npy("<i8", "(1,)", &lengths))]);
    let e = err(&path);
    assert!(e.contains("`obs` declares shape") && e.contains("bomb.npz"), "{e}");
}

#[test]
fn lengths_whose_sum_overflows_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lengths.npz");
    let obs: Vec<u8> = [0.0f32, 1.0, 2.0, 3.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let lengths: Vec<u8> = [i64::MAX, i64::MAX, 10].iter().flat_map(|v| v.to_le_bytes()).collect();
    npz(&path, &[("obs", npy("<f4", "(4, 1)", &obs)), ("lengths", npy("<i8", "(3,)", &lengths))]);
    let e = err(&path);
    assert!(e.contains("`lengths` sum to more than"), "{e}");
}

#[cfg(unix)]
#[test]
fn a_fifo_named_like_a_csv_is_refused_not_read() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("demo.csv");
    let status = std::process::Command::new("mkfifo").arg(&fifo).status();
    if !status.is_ok_and(|s| s.success()) {
        return; // no mkfifo here
    }
    assert!(err(&fifo).contains("not a regular file"));
    // In a folder of demonstrations it is not a demonstration.
    std::fs::write(dir.path().join("a.csv"), "x\n0\n1\n2\n").unwrap();
    let demos = read_demonstrations(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!(demos.len(), 1);
}

#[test]
fn messages_name_the_real_cause() {
    let dir = tempfile::tempdir().unwrap();
    let lengths: Vec<u8> = 2i64.to_le_bytes().to_vec();
    // A float64 array with a short payload is truncated, not of the wrong dtype.
    let short = dir.path().join("short.npz");
    npz(&short, &[("obs", npy("<f8", "(2, 1)", &1.0f64.to_le_bytes())), ("lengths", npy("<i8", "(1,)", &lengths))]);
    let e = err(&short);
    assert!(e.contains("`obs` is truncated"), "{e}");
    // A finite 1e300 is out of float32's range, not "not finite".
    let big = dir.path().join("big.npz");
    let obs: Vec<u8> = [1e300f64, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    npz(&big, &[("obs", npy("<f8", "(2, 1)", &obs)), ("lengths", npy("<i8", "(1,)", &lengths))]);
    let e = err(&big);
    assert!(e.contains("outside float32's range"), "{e}");
    let csv = dir.path().join("big.csv");
    std::fs::write(&csv, "x\n1e300\n0\n").unwrap();
    let e = err(&csv);
    assert!(e.contains("line 2, column 1") && e.contains("outside float32's range"), "{e}");
}
