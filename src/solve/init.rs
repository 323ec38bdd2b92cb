//! `--init FILE.json`: a previous solution's trajectory (the JSON of `--out F.json`) as the
//! start of a solve. Parsed and checked here; the shell reads the file.

use super::options::OptionError;
use serde_json::Value;

/// Columns by name over non-decreasing times (a repeated time is a jump).
#[derive(Clone, Debug, PartialEq)]
pub struct Initial {
    pub t: Vec<f64>,
    pub columns: Vec<(String, Vec<f64>)>,
}

impl Initial {
    /// The JSON object `{"t": [...], "x": [...], ...}` written by `--out F.json`.
    pub fn from_json(text: &str) -> Result<Self, OptionError> {
        let bad = |why: String| OptionError(format!("--init: {why}"));
        let value: Value = serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let Value::Object(map) = value else { return Err(bad("expected an object of columns".into())) };
        let column = |name: &str, v: &Value| -> Result<Vec<f64>, OptionError> {
            let Value::Array(items) = v else { return Err(bad(format!("`{name}` is not an array"))) };
            items
                .iter()
                .map(|x| {
                    x.as_f64()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| bad(format!("`{name}` holds a value that is not a finite number")))
                })
                .collect()
        };
        let t = column("t", map.get("t").ok_or_else(|| bad("no `t` column".into()))?)?;
        // A time given twice is a jump (a switch of a bang-bang control: its values on
        // either side, as the solutions on arcs write it).
        if t.len() < 2 || t.windows(2).any(|w| w[1] < w[0]) || t[t.len() - 1] <= t[0] {
            return Err(bad("`t` needs at least two increasing times (a time may repeat at a jump)".into()));
        }
        let mut columns = Vec::new();
        for (name, v) in map.iter().filter(|(k, _)| k.as_str() != "t") {
            let c = column(name, v)?;
            if c.len() != t.len() {
                return Err(bad(format!("`{name}` has {} values for {} times", c.len(), t.len())));
            }
            columns.push((name.clone(), c));
        }
        Ok(Initial { t, columns })
    }

    /// The column `name` at time `time`, linearly interpolated (held beyond the ends).
    pub fn at(&self, name: &str, time: f64) -> Option<f64> {
        let (_, c) = self.columns.iter().find(|(n, _)| n == name)?;
        let k = self.t.partition_point(|&ti| ti <= time);
        Some(match k {
            0 => c[0],
            k if k >= self.t.len() => c[self.t.len() - 1],
            k => {
                let (a, b) = (self.t[k - 1], self.t[k]);
                c[k - 1] + (c[k] - c[k - 1]) * (time - a) / (b - a)
            }
        })
    }

    pub fn final_time(&self) -> f64 {
        self.t[self.t.len() - 1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_interpolates_and_refuses_what_is_wrong() {
        let i = Initial::from_json(r#"{"t": [0, 1, 2], "x": [0, 10, 20]}"#).unwrap();
        assert_eq!(i.at("x", 0.5), Some(5.0));
        assert_eq!(i.at("x", 3.0), Some(20.0));
        assert_eq!(i.at("y", 0.5), None);
        assert_eq!(i.final_time(), 2.0);
        // A jump at t = 1 (the time written twice): each side keeps its own value.
        let j = Initial::from_json(r#"{"t": [0, 1, 1, 2], "u": [-1, -1, 1, 1]}"#).unwrap();
        assert_eq!((j.at("u", 0.5), j.at("u", 1.0), j.at("u", 1.5)), (Some(-1.0), Some(1.0), Some(1.0)));
        for bad in [
            r#"[1, 2]"#,
            r#"{"x": [1]}"#,
            r#"{"t": [0, 0], "x": [1, 2]}"#,
            r#"{"t": [0, 2, 1], "x": [1, 2, 3]}"#,
            r#"{"t": [0, 1], "x": [1]}"#,
            r#"{"t": [0, 1], "x": [1, "a"]}"#,
            "nope",
        ] {
            assert!(Initial::from_json(bad).is_err(), "{bad}");
        }
    }
}
