//! The BOP results CSV (BOP19 format): one line per estimate,
//! `scene_id,im_id,obj_id,score,R,t,time`, `R` the 9 entries of the
//! model-to-camera rotation row-major and `t` its translation in
//! millimetres (both separated by spaces), `time` the seconds spent on the
//! whole image (the same on every line of an image, `-1` if unknown).

use std::collections::BTreeMap;

use universal6d_core::Sim3;

/// One estimate of the results file.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence (higher is more confident).
    pub score: f64,
    /// Model to camera, rigid, metres.
    pub pose: Sim3,
    /// Seconds spent on the image.
    pub time_s: f64,
}

/// The CSV header line.
pub const HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// The results file for `rows`, header first.
pub fn results_csv(rows: &[ResultRow]) -> String {
    let mut s = format!("{HEADER}\n");
    for r in rows {
        let m = r.pose.rotation.matrix();
        let rot: Vec<String> = (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| format!("{:.9}", m[(i, j)]))
            .collect();
        let t: Vec<String> = r
            .pose
            .translation
            .iter()
            .map(|v| format!("{:.6}", v * 1e3))
            .collect();
        s += &format!(
            "{},{},{},{:.6},{},{},{:.6}\n",
            r.scene_id,
            r.im_id,
            r.obj_id,
            r.score,
            rot.join(" "),
            t.join(" "),
            r.time_s
        );
    }
    s
}

/// Checks a results file against the format (the header, 7 fields per
/// line, whole-number ids, 9 rotation entries that form a rotation, 3
/// translation entries, finite numbers, one time per image) and returns
/// its number of estimates.
///
/// # Errors
/// The first violation, with its line number.
pub fn check_results_csv(text: &str) -> Result<usize, String> {
    let mut lines = text.lines();
    match lines.next() {
        Some(h) if h.trim() == HEADER => {}
        h => {
            return Err(format!(
                "line 1: the header must be {HEADER:?}, found {h:?}"
            ));
        }
    }
    let mut times: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    let mut n = 0;
    for (i, line) in lines.enumerate() {
        let at = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let [scene, im, obj, score, r, t, time] = f[..] else {
            return Err(format!("line {at}: {} fields, expected 7", f.len()));
        };
        let id = |s: &str, what: &str| {
            s.trim()
                .parse::<u32>()
                .map_err(|_| format!("line {at}: {what} {s:?} is not a non-negative whole number"))
        };
        let num = |s: &str, what: &str| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("line {at}: {what} {s:?} is not a finite number"))
        };
        let key = (id(scene, "scene_id")?, id(im, "im_id")?);
        id(obj, "obj_id")?;
        num(score, "score")?;
        let rs: Vec<f64> = r
            .split_whitespace()
            .map(|v| num(v, "an entry of R"))
            .collect::<Result<_, _>>()?;
        if rs.len() != 9 {
            return Err(format!("line {at}: R has {} entries, expected 9", rs.len()));
        }
        let m = nalgebra::Matrix3::from_row_slice(&rs);
        let off = (m.transpose() * m - nalgebra::Matrix3::identity()).amax();
        if off > 1e-4 || m.determinant() <= 0.0 {
            return Err(format!(
                "line {at}: R is not a rotation (R^T R off by {off:.1e}, det {:.3})",
                m.determinant()
            ));
        }
        let ts = t
            .split_whitespace()
            .map(|v| num(v, "an entry of t"))
            .collect::<Result<Vec<_>, _>>()?;
        if ts.len() != 3 {
            return Err(format!("line {at}: t has {} entries, expected 3", ts.len()));
        }
        let time = num(time, "time")?;
        if let Some(prev) = times.insert(key, time)
            && prev != time
        {
            return Err(format!(
                "line {at}: image {}/{} has times {prev} and {time}: the time is per image, the same on all its lines",
                key.0, key.1
            ));
        }
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn written_files_pass_the_check_and_carry_millimetres() {
        let pose = Sim3::rigid(
            Rotation3::new(Vector3::new(0.1, 0.2, 0.3)),
            Vector3::new(0.01, -0.02, 0.75),
        );
        let rows = [
            ResultRow {
                scene_id: 1,
                im_id: 3,
                obj_id: 5,
                score: 0.5,
                pose,
                time_s: 1.25,
            },
            ResultRow {
                scene_id: 1,
                im_id: 3,
                obj_id: 6,
                score: 0.25,
                pose,
                time_s: 1.25,
            },
        ];
        let csv = results_csv(&rows);
        assert_eq!(check_results_csv(&csv), Ok(2));
        let line = csv.lines().nth(1).unwrap();
        assert!(line.starts_with("1,3,5,0.500000,"), "{line}");
        assert!(
            line.contains(",10.000000 -20.000000 750.000000,1.250000"),
            "{line}"
        );
    }

    #[test]
    fn format_violations_are_found_with_their_line() {
        let ok = "scene_id,im_id,obj_id,score,R,t,time\n1,0,2,0.9,1 0 0 0 1 0 0 0 1,0 0 500,0.5\n";
        assert_eq!(check_results_csv(ok), Ok(1));
        let bad = |s: &str| check_results_csv(s).unwrap_err();
        assert!(bad("scene,im\n").contains("header"));
        assert!(bad(&ok.replace(",0.5\n", "\n")).contains("6 fields"));
        assert!(bad(&ok.replace("1 0 0 0 1 0 0 0 1", "1 0 0 0 1 0 0 0")).contains("8 entries"));
        assert!(
            bad(&ok.replace("1 0 0 0 1 0 0 0 1", "2 0 0 0 1 0 0 0 1")).contains("not a rotation")
        );
        assert!(bad(&ok.replace("0 0 500", "0 nan 500")).contains("finite"));
        assert!(bad(&ok.replace("1,0,2", "-1,0,2")).contains("scene_id"));
        let two_times = format!("{ok}1,0,3,0.9,1 0 0 0 1 0 0 0 1,0 0 500,0.75\n");
        assert!(bad(&two_times).contains("per image"));
    }
}
