//! Splitting an evaluation across processes: shard `i` of `n` takes the
//! objects whose id hashes (64-bit FNV-1a, fixed forever) to `i` modulo
//! `n`. The split depends on the id alone, not on the order or number of
//! frames, so a shard's objects are the same on any machine and after the
//! dataset grows.

use std::fmt;

use crate::EvalError;

/// One of `count` disjoint parts of a dataset's objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Which part, `0..count`.
    pub index: usize,
    /// How many parts.
    pub count: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Self::ALL
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The 64-bit FNV-1a hash.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn bad(spec: &str, why: impl fmt::Display) -> EvalError {
    EvalError::Shard(format!(
        "--shard {spec:?}: {why}; expected i/n with 0 <= i < n (e.g. 0/4), or auto"
    ))
}

impl Shard {
    /// Everything: shard 0 of 1.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`.
    ///
    /// # Errors
    /// [`EvalError::Shard`] unless `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Self, EvalError> {
        if index >= count {
            return Err(EvalError::Shard(format!(
                "shard {index}/{count}: the index must be below the count (shards are numbered from 0)"
            )));
        }
        Ok(Self { index, count })
    }

    /// Whether the object `id` belongs to this shard.
    pub fn contains(&self, id: &str) -> bool {
        self.count <= 1 || fnv1a(id.as_bytes()) % self.count as u64 == self.index as u64
    }

    /// Parses `i/n`, or takes the shard from the scheduler's environment
    /// (`env` looks a variable up; pass `|k| std::env::var(k).ok()`):
    ///
    /// * `auto`: a Slurm job array (`SLURM_ARRAY_TASK_ID`, `_COUNT`, and
    ///   `_MIN` and `_STEP` when the array does not start at 0 or skips);
    /// * `auto/N`: the index from Slurm or a Kubernetes Indexed Job
    ///   (`JOB_COMPLETION_INDEX`, which comes without the count: `N` is the
    ///   Job's `completions`).
    ///
    /// ```
    /// use universal6d_eval::Shard;
    ///
    /// let no_env = |_: &str| None;
    /// assert_eq!(Shard::parse("2/5", no_env).unwrap(), Shard::new(2, 5).unwrap());
    /// let k8s = |k: &str| (k == "JOB_COMPLETION_INDEX").then(|| "3".to_string());
    /// assert_eq!(Shard::parse("auto/8", k8s).unwrap(), Shard::new(3, 8).unwrap());
    /// assert!(Shard::parse("5/5", no_env).is_err());
    /// ```
    ///
    /// # Errors
    /// [`EvalError::Shard`] saying what is wrong and what was expected.
    pub fn parse(spec: &str, env: impl Fn(&str) -> Option<String>) -> Result<Self, EvalError> {
        let num = |s: &str, what: &str| -> Result<usize, EvalError> {
            s.trim()
                .parse::<usize>()
                .map_err(|e| bad(spec, format!("{what} {s:?} is not a whole number ({e})")))
        };
        let (i, n) = spec
            .split_once('/')
            .map_or((spec.trim(), None), |(i, n)| (i.trim(), Some(n)));
        if i != "auto" {
            let n = n.ok_or_else(|| bad(spec, "no count"))?;
            return Self::new(num(i, "the index")?, num(n, "the count")?).map_err(|e| bad(spec, e));
        }
        let given = n.map(|n| num(n, "the count")).transpose()?;
        let var = |k: &str| -> Result<Option<usize>, EvalError> {
            env(k)
                .map(|v| {
                    v.trim()
                        .parse::<usize>()
                        .map_err(|e| bad(spec, format!("${k} = {v:?} is not a whole number ({e})")))
                })
                .transpose()
        };
        if let Some(id) = var("SLURM_ARRAY_TASK_ID")? {
            let min = var("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = var("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            let count = var("SLURM_ARRAY_TASK_COUNT")?;
            let index = id.checked_sub(min).map(|d| d / step).ok_or_else(|| {
                bad(
                    spec,
                    format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}"),
                )
            })?;
            let count = match (count, given) {
                (Some(c), Some(g)) if c != g => {
                    return Err(bad(
                        spec,
                        format!("the count {g} differs from SLURM_ARRAY_TASK_COUNT {c}"),
                    ));
                }
                (Some(c), _) | (None, Some(c)) => c,
                (None, None) => {
                    return Err(bad(
                        spec,
                        "SLURM_ARRAY_TASK_COUNT is not set; use auto/N with N the array's size",
                    ));
                }
            };
            return Self::new(index, count).map_err(|e| bad(spec, e));
        }
        if let Some(index) = var("JOB_COMPLETION_INDEX")? {
            let count = given.ok_or_else(|| {
                bad(
                    spec,
                    "a Kubernetes Indexed Job gives JOB_COMPLETION_INDEX but not the count; use auto/N with N the Job's completions",
                )
            })?;
            return Self::new(index, count).map_err(|e| bad(spec, e));
        }
        Err(bad(
            spec,
            "auto found neither SLURM_ARRAY_TASK_ID (a Slurm job array) nor JOB_COMPLETION_INDEX (a Kubernetes Indexed Job)",
        ))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn shards_partition_the_ids_and_spread_them() {
        let ids: Vec<String> = (0..1000)
            .map(|i| format!("scene_{}_{}", i / 4, i % 4))
            .collect();
        let mut per = [0usize; 4];
        for id in &ids {
            let owners: Vec<usize> = (0..4)
                .filter(|&i| Shard::new(i, 4).unwrap().contains(id))
                .collect();
            assert_eq!(owners.len(), 1, "{id}: {owners:?}");
            per[owners[0]] += 1;
            assert!(Shard::ALL.contains(id));
        }
        // Binomial(1000, 1/4): 250 ± 14 (1 sigma); every shard within 4 sigma.
        assert!(per.iter().all(|&n| (194..=306).contains(&n)), "{per:?}");
        // The hash is part of the file format: fixed values.
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn specs_parse_from_text_and_schedulers() {
        assert_eq!(
            Shard::parse(" 1 / 3 ", env(&[])).unwrap(),
            Shard::new(1, 3).unwrap()
        );
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "7"),
            ("SLURM_ARRAY_TASK_COUNT", "10"),
        ];
        assert_eq!(
            Shard::parse("auto", env(&slurm)).unwrap(),
            Shard::new(7, 10).unwrap()
        );
        // --array=1-10: ids 1..=10, min 1.
        let from1 = [
            ("SLURM_ARRAY_TASK_ID", "10"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "10"),
        ];
        assert_eq!(
            Shard::parse("auto", env(&from1)).unwrap(),
            Shard::new(9, 10).unwrap()
        );
        // --array=0-10:2: ids 0, 2, ..., 10, six tasks.
        let step = [
            ("SLURM_ARRAY_TASK_ID", "6"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "6"),
        ];
        assert_eq!(
            Shard::parse("auto", env(&step)).unwrap(),
            Shard::new(3, 6).unwrap()
        );
        let k8s = [("JOB_COMPLETION_INDEX", "0")];
        assert_eq!(
            Shard::parse("auto/2", env(&k8s)).unwrap(),
            Shard::new(0, 2).unwrap()
        );
    }

    #[test]
    fn bad_specs_say_what_is_wrong() {
        let e = |s: &str, v: &[(&str, &str)]| Shard::parse(s, env(v)).unwrap_err().to_string();
        assert!(
            e("3/3", &[]).contains("below the count"),
            "{}",
            e("3/3", &[])
        );
        assert!(e("x/3", &[]).contains("not a whole number"));
        assert!(e("2", &[]).contains("no count"));
        assert!(e("auto", &[]).contains("neither SLURM_ARRAY_TASK_ID"));
        let k8s = [("JOB_COMPLETION_INDEX", "1")];
        assert!(e("auto", &k8s).contains("completions"));
        assert!(e("auto/1", &k8s).contains("below the count"));
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert!(e("auto/3", &slurm).contains("differs"));
        let odd = [("SLURM_ARRAY_TASK_ID", "one")];
        assert!(e("auto", &odd).contains("SLURM_ARRAY_TASK_ID"));
    }
}
