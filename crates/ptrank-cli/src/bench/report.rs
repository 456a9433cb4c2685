//! What every benchmark reports: one JSON line per measurement and the peak memory.

/// Prints one JSON line `{"peer": "ptrank", "mode": mode, ...fields}`.
pub fn print_line(mode: &str, fields: serde_json::Value) {
    let mut obj = serde_json::json!({ "peer": "ptrank", "mode": mode });
    if let (Some(o), Some(f)) = (obj.as_object_mut(), fields.as_object()) {
        o.extend(f.clone());
    }
    println!("{obj}");
}

/// Peak resident memory of this process so far (Linux `VmHWM`), in MiB.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
