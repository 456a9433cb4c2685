//! The checks every command runs on its outputs before the work starts: the output path can be
//! written, a folder there is empty or ptrank's own (it is replaced, never merged into or
//! deleted otherwise), and the output is not, does not hold, and does not sit inside an input.

use std::path::Path;

use anyhow::Result;
use ptrank_core::io::{check_apart, check_output_dir, check_output_file};

fn given<'a>(inputs: &[Option<&'a Path>]) -> Vec<&'a Path> {
    inputs.iter().flatten().copied().collect()
}

/// A folder output at `out`, apart from the given `inputs`.
pub fn folder(out: &Path, inputs: &[Option<&Path>]) -> Result<()> {
    check_apart(out, &given(inputs))?;
    check_output_dir(out)?;
    Ok(())
}

/// A file output at `out` (`-` is standard output), apart from the given `inputs`.
pub fn file(out: &Path, inputs: &[Option<&Path>]) -> Result<()> {
    check_apart(out, &given(inputs))?;
    check_output_file(out)?;
    Ok(())
}
