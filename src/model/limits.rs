//! Safe tendon loads: the optional `limits:` block of `robot.yaml`, for all tendons
//! at once or per tendon, with the hysteresis and minimum duration that keep the
//! alarms built on them from chattering at 200 Hz.

use serde::{Deserialize, Serialize};

/// Defaults of the alarm rule (documented in the README): a limit must be crossed
/// for 50 ms (10 frames at 200 Hz) to raise, and the tension must come back by
/// 0.3 N (about three times the per-frame tension SD of the fixtures) for as long to
/// clear.
pub const DEFAULT_HYSTERESIS_N: f64 = 0.3;
pub const DEFAULT_MIN_DURATION_S: f64 = 0.05;
/// A rate alarm clears below this fraction of its limit.
pub const RATE_CLEAR_FRACTION: f64 = 0.8;

/// The limits of one tendon; `None` where it has none.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TendonLimits {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tension_n: Option<f64>,
    /// A slack margin: below it the tendon is about to go slack.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_tension_n: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_rate_n_per_s: Option<f64>,
}

impl TendonLimits {
    fn is_empty(&self) -> bool {
        *self == TendonLimits::default()
    }

    /// `self` where it sets a limit, else `base`.
    fn over(self, base: TendonLimits) -> TendonLimits {
        TendonLimits {
            max_tension_n: self.max_tension_n.or(base.max_tension_n),
            min_tension_n: self.min_tension_n.or(base.min_tension_n),
            max_rate_n_per_s: self.max_rate_n_per_s.or(base.max_rate_n_per_s),
        }
    }
}

/// One tendon's entry in the file's `tendons:` list (1-based, as users count).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TendonLimitsFile {
    pub tendon: i64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tension_n: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_tension_n: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_rate_n_per_s: Option<f64>,
}

impl TendonLimitsFile {
    fn limits(&self) -> TendonLimits {
        TendonLimits {
            max_tension_n: self.max_tension_n,
            min_tension_n: self.min_tension_n,
            max_rate_n_per_s: self.max_rate_n_per_s,
        }
    }
}

/// The `limits:` block as written in `robot.yaml` (explicit fields rather than
/// serde's `flatten`, which cannot be combined with `deny_unknown_fields`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tension_n: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_tension_n: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_rate_n_per_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hysteresis_n: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_duration_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tendons: Vec<TendonLimitsFile>,
}

impl LimitsFile {
    fn all(&self) -> TendonLimits {
        TendonLimits {
            max_tension_n: self.max_tension_n,
            min_tension_n: self.min_tension_n,
            max_rate_n_per_s: self.max_rate_n_per_s,
        }
    }
}

/// Validated limits, one entry per tendon.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Limits {
    pub per_tendon: Vec<TendonLimits>,
    pub hysteresis_n: f64,
    pub min_duration_s: f64,
}

/// A limit that cannot be used: the field and why.
#[derive(Debug, Clone, PartialEq)]
pub struct LimitError {
    pub field: String,
    pub reason: String,
}

impl Limits {
    /// No limits on any of `tendons`.
    pub fn none(tendons: usize) -> Limits {
        Limits {
            per_tendon: vec![TendonLimits::default(); tendons],
            hysteresis_n: DEFAULT_HYSTERESIS_N,
            min_duration_s: DEFAULT_MIN_DURATION_S,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.per_tendon.iter().all(TendonLimits::is_empty)
    }

    /// The file's block for a robot of `tendons` tendons; every number is checked.
    pub fn from_file(f: &LimitsFile, tendons: usize) -> Result<Limits, LimitError> {
        let bad = |field: String, reason: String| LimitError { field, reason };
        check(&f.all(), "limits")?;
        let mut per_tendon = vec![f.all(); tendons];
        for (k, t) in f.tendons.iter().enumerate() {
            if t.tendon < 1 || t.tendon as usize > tendons {
                return Err(bad(
                    format!("limits.tendons[{k}].tendon"),
                    format!("must be 1 to {tendons}, got {}", t.tendon),
                ));
            }
            check(&t.limits(), &format!("limits.tendons[{k}]"))?;
            let i = t.tendon as usize - 1;
            per_tendon[i] = t.limits().over(per_tendon[i]);
        }
        let hysteresis_n = f.hysteresis_n.unwrap_or(DEFAULT_HYSTERESIS_N);
        if !(hysteresis_n.is_finite() && hysteresis_n >= 0.0) {
            return Err(bad(
                "limits.hysteresis_n".into(),
                format!("must be a number ≥ 0, got {hysteresis_n}"),
            ));
        }
        let min_duration_s = f.min_duration_s.unwrap_or(DEFAULT_MIN_DURATION_S);
        if !(min_duration_s.is_finite() && (0.0..=60.0).contains(&min_duration_s)) {
            return Err(bad(
                "limits.min_duration_s".into(),
                format!("must be 0 to 60 s, got {min_duration_s}"),
            ));
        }
        let limits = Limits {
            per_tendon,
            hysteresis_n,
            min_duration_s,
        };
        limits
            .check_order()
            .map_err(|(i, reason)| bad(format!("limits (tendon {})", i + 1), reason))?;
        Ok(limits)
    }

    /// The limits with `overrides` (the command line's) set on every tendon.
    pub fn overridden(mut self, overrides: TendonLimits) -> Result<Limits, LimitError> {
        check(&overrides, "--limits")?;
        for t in &mut self.per_tendon {
            *t = overrides.over(*t);
        }
        self.check_order().map_err(|(i, reason)| LimitError {
            field: format!("--max-tension-n / --min-tension-n (tendon {})", i + 1),
            reason,
        })?;
        Ok(self)
    }

    /// The file's block that reads back as these limits (per-tendon entries only
    /// where tendons differ from the first).
    pub fn to_file(&self) -> Option<LimitsFile> {
        if self.is_empty() {
            return None;
        }
        let all = self.per_tendon.first().copied().unwrap_or_default();
        let tendons = self
            .per_tendon
            .iter()
            .enumerate()
            .filter(|(_, t)| **t != all)
            .map(|(i, t)| TendonLimitsFile {
                tendon: i as i64 + 1,
                max_tension_n: t.max_tension_n,
                min_tension_n: t.min_tension_n,
                max_rate_n_per_s: t.max_rate_n_per_s,
            })
            .collect();
        Some(LimitsFile {
            max_tension_n: all.max_tension_n,
            min_tension_n: all.min_tension_n,
            max_rate_n_per_s: all.max_rate_n_per_s,
            hysteresis_n: Some(self.hysteresis_n),
            min_duration_s: Some(self.min_duration_s),
            tendons,
        })
    }

    /// A slack margin above the maximum would keep both alarms raised for ever.
    fn check_order(&self) -> Result<(), (usize, String)> {
        for (i, t) in self.per_tendon.iter().enumerate() {
            if let (Some(lo), Some(hi)) = (t.min_tension_n, t.max_tension_n) {
                if lo + self.hysteresis_n >= hi {
                    return Err((
                        i,
                        format!(
                            "min_tension_n ({lo}) + hysteresis_n ({}) must stay below max_tension_n ({hi})",
                            self.hysteresis_n
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

fn check(t: &TendonLimits, at: &str) -> Result<(), LimitError> {
    let finite = |name: &str, v: Option<f64>, positive: bool| match v {
        Some(x) if !x.is_finite() || (positive && x <= 0.0) => Err(LimitError {
            field: format!("{at}.{name}"),
            reason: if positive {
                format!("must be a positive number, got {x}")
            } else {
                format!("must be a finite number, got {x}")
            },
        }),
        _ => Ok(()),
    };
    finite("max_tension_n", t.max_tension_n, false)?;
    finite("min_tension_n", t.min_tension_n, false)?;
    finite("max_rate_n_per_s", t.max_rate_n_per_s, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(yaml: &str) -> LimitsFile {
        serde_saphyr::from_str(yaml).unwrap()
    }

    #[test]
    fn per_tendon_entries_override_the_common_limits() {
        let f = file(
            "max_tension_n: 12\nmin_tension_n: 0.05\ntendons:\n  - tendon: 2\n    max_tension_n: 8\n",
        );
        let l = Limits::from_file(&f, 3).unwrap();
        assert_eq!(l.per_tendon[0].max_tension_n, Some(12.0));
        assert_eq!(l.per_tendon[1].max_tension_n, Some(8.0));
        assert_eq!(l.per_tendon[1].min_tension_n, Some(0.05));
        assert_eq!(l.hysteresis_n, DEFAULT_HYSTERESIS_N);
        let back = Limits::from_file(&l.to_file().unwrap(), 3).unwrap();
        assert_eq!(back, l);
        let cli = l
            .overridden(TendonLimits {
                max_tension_n: Some(10.0),
                ..Default::default()
            })
            .unwrap();
        assert!(cli.per_tendon.iter().all(|t| t.max_tension_n == Some(10.0)));
    }

    #[test]
    fn bad_limits_name_their_field() {
        let e = Limits::from_file(&file("tendons:\n  - tendon: 5\n    max_tension_n: 3\n"), 4)
            .unwrap_err();
        assert_eq!(e.field, "limits.tendons[0].tendon");
        let e = Limits::from_file(&file("max_rate_n_per_s: -1\n"), 4).unwrap_err();
        assert_eq!(e.field, "limits.max_rate_n_per_s");
        let e = Limits::from_file(&file("max_tension_n: 1\nmin_tension_n: 0.9\n"), 4).unwrap_err();
        assert!(e.reason.contains("must stay below"), "{}", e.reason);
        assert!(serde_saphyr::from_str::<LimitsFile>("max_tension: 3\n").is_err());
    }
}
