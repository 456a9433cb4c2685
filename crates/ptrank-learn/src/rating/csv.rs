//! The rating model's CSV files: comparisons in (`image_a,image_b,winner`), ratings out
//! (`image,rating_mean,rating_sd,rating,rank`). Writers are atomic; reader errors are one line
//! naming the file and line.

use std::path::Path;

use ptrank_core::io::write_file_atomically;
use ptrank_core::{Error, Result};

use super::{Preference, Rating, Winner};

/// Reads `image_a,image_b,winner` comparisons (a header naming those columns, in any order;
/// other columns ignored). `winner` is `a`, `b` (any case) or one of the two image names.
/// Errors name the file and line.
pub fn read_preferences_csv(path: &Path) -> Result<Vec<Preference>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (header_line, header) =
        lines.next().ok_or_else(|| Error::format(path, "empty file: expected a header `image_a,image_b,winner`"))?;
    let header = split_csv_line(header.trim_start_matches('\u{feff}'))
        .map_err(|m| Error::format(path, format!("line {}: {m}", header_line + 1)))?;
    let col = |name: &str| {
        header.iter().position(|h| h.eq_ignore_ascii_case(name)).ok_or_else(|| {
            Error::format(path, format!("missing column `{name}` in the header (expected image_a,image_b,winner)"))
        })
    };
    let (ca, cb, cw) = (col("image_a")?, col("image_b")?, col("winner")?);
    let mut out = Vec::new();
    for (i, line) in lines {
        let at = |m: String| Error::format(path, format!("line {}: {m}", i + 1));
        let fields = split_csv_line(line).map_err(at)?;
        if fields.len() != header.len() {
            return Err(at(format!("{} fields, but the header has {}", fields.len(), header.len())));
        }
        let (a, b, w) = (&fields[ca], &fields[cb], &fields[cw]);
        if a.is_empty() || b.is_empty() {
            return Err(at("empty image name".into()));
        }
        if a == b {
            return Err(at(format!("compares `{a}` with itself")));
        }
        let is_a = w.eq_ignore_ascii_case("a") || w == a;
        let is_b = w.eq_ignore_ascii_case("b") || w == b;
        let winner = match (is_a, is_b) {
            (true, false) => Winner::A,
            (false, true) => Winner::B,
            (true, true) => return Err(at(format!("winner `{w}` is ambiguous (a letter and an image name)"))),
            (false, false) => {
                return Err(at(format!("winner `{w}` is neither `a`, `b`, `{a}` nor `{b}`")));
            }
        };
        out.push(Preference { a: a.clone(), b: b.clone(), winner });
    }
    if out.is_empty() {
        return Err(Error::format(path, "no comparisons after the header"));
    }
    Ok(out)
}

/// Writes comparisons as `image_a,image_b,winner` (winner `a` or `b`), atomically.
pub fn write_preferences_csv(path: &Path, comparisons: &[Preference]) -> Result<()> {
    write_file_atomically(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "image_a,image_b,winner").map_err(io)?;
        for p in comparisons {
            let winner = if p.winner == Winner::A { "a" } else { "b" };
            writeln!(w, "{},{},{winner}", csv_field(&p.a), csv_field(&p.b)).map_err(io)?;
        }
        Ok(())
    })
}

/// Writes `image,rating_mean,rating_sd,rating,rank`, best first, atomically.
pub fn write_ratings_csv(path: &Path, ratings: &[Rating]) -> Result<()> {
    let mut sorted: Vec<&Rating> = ratings.iter().collect();
    sorted.sort_by_key(|r| r.rank);
    write_file_atomically(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "image,rating_mean,rating_sd,rating,rank").map_err(io)?;
        for r in sorted {
            writeln!(w, "{},{},{},{},{}", csv_field(&r.id), r.mean, r.sd, r.normalised, r.rank).map_err(io)?;
        }
        Ok(())
    })
}

/// Reads a ratings CSV written by [`write_ratings_csv`].
pub fn read_ratings_csv(path: &Path) -> Result<Vec<Rating>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let expected = ["image", "rating_mean", "rating_sd", "rating", "rank"];
    let (_, header) = lines
        .next()
        .ok_or_else(|| Error::format(path, format!("empty file: expected a header `{}`", expected.join(","))))?;
    let header = split_csv_line(header.trim_start_matches('\u{feff}')).map_err(|m| Error::format(path, m))?;
    if header != expected {
        return Err(Error::format(path, format!("header must be `{}`", expected.join(","))));
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        let at = |m: String| Error::format(path, format!("line {}: {m}", i + 1));
        let f = split_csv_line(line).map_err(at)?;
        if f.len() != expected.len() {
            return Err(at(format!("{} fields, expected {}", f.len(), expected.len())));
        }
        let number = |k: usize| {
            f[k].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| at(format!("`{}` = `{}` is not a finite number", expected[k], f[k])))
        };
        let rank = f[4].parse::<usize>().map_err(|_| at(format!("`rank` = `{}` is not a positive integer", f[4])))?;
        out.push(Rating { id: f[0].clone(), mean: number(1)?, sd: number(2)?, normalised: number(3)?, rank });
    }
    Ok(out)
}

/// Splits one CSV line: fields trimmed, double-quoted fields may hold commas and `""` quotes.
fn split_csv_line(line: &str) -> std::result::Result<Vec<String>, String> {
    let mut fields = Vec::new();
    let mut chars = line.trim_end_matches('\r').chars().peekable();
    loop {
        while chars.next_if(|c| *c == ' ' || *c == '\t').is_some() {}
        let mut field = String::new();
        if chars.next_if_eq(&'"').is_some() {
            loop {
                match chars.next() {
                    Some('"') if chars.next_if_eq(&'"').is_some() => field.push('"'),
                    Some('"') => break,
                    Some(c) => field.push(c),
                    None => return Err("unterminated quoted field".into()),
                }
            }
            while chars.next_if(|c| *c == ' ' || *c == '\t').is_some() {}
            if !matches!(chars.peek(), None | Some(',')) {
                return Err("text after a closing quote".into());
            }
        } else {
            while let Some(c) = chars.next_if(|c| *c != ',') {
                field.push(c);
            }
            field = field.trim().to_owned();
        }
        fields.push(field);
        if chars.next().is_none() {
            return Ok(fields);
        }
    }
}

/// Quotes a field when it needs it.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) || s.trim() != s {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_lines_split_with_quotes() {
        assert_eq!(split_csv_line(r#" a.png , "b,1.png","say ""hi""" "#).unwrap(), ["a.png", "b,1.png", "say \"hi\""]);
        assert_eq!(split_csv_line("x,,y").unwrap(), ["x", "", "y"]);
        assert!(split_csv_line(r#""open"#).is_err());
        assert_eq!(split_csv_line(&csv_field("a,\"b")).unwrap(), ["a,\"b"]);
    }
}
