//! Checked reads of scene values: a real within its range, a count above its least, one of
//! two alternative keys. Each error names the key and the value at its line.

use toml::Spanned;

use super::locate::Source;
use super::ConfigError;

/// The message of a value that must be above zero.
pub(super) const POSITIVE: &str = "must be positive";

impl Source<'_> {
    /// A required-or-defaulted finite real for which `ok` holds; `what` says the range.
    pub(super) fn real(
        &self,
        v: &Option<Spanned<f64>>,
        key: &str,
        default: Option<f64>,
        ok: impl Fn(f64) -> bool,
        what: &str,
    ) -> Result<f64, ConfigError> {
        match v {
            Some(s) => {
                let x = *s.get_ref();
                if x.is_finite() && ok(x) {
                    Ok(x)
                } else {
                    Err(self.at(Some(s.span()), key, format!("value {x} {what}")))
                }
            }
            None => default.ok_or_else(|| self.at(None, key, "is required".to_string())),
        }
    }

    /// A required real (the key has no default).
    pub(super) fn required_real(
        &self,
        v: &Spanned<f64>,
        key: &str,
        ok: impl Fn(f64) -> bool,
        what: &str,
    ) -> Result<f64, ConfigError> {
        self.real(&Some(v.clone()), key, None, ok, what)
    }

    /// An integer of at least `min`.
    pub(super) fn count(&self, v: &Spanned<i64>, key: &str, min: i64) -> Result<u64, ConfigError> {
        let x = *v.get_ref();
        if x >= min {
            Ok(x as u64)
        } else {
            Err(self.at(Some(v.span()), key, format!("value {x} must be ≥ {min}")))
        }
    }

    /// Exactly one of the two keys `keys` is given.
    pub(super) fn exactly_one<A, B>(
        &self,
        a: &Option<Spanned<A>>,
        b: &Option<Spanned<B>>,
        keys: (&str, &str),
    ) -> Result<(), ConfigError> {
        match (a, b) {
            (Some(_), Some(sb)) => Err(self.at(
                Some(sb.span()),
                keys.1,
                format!("give either `{}` or `{}`, not both", keys.0, keys.1),
            )),
            (None, None) => Err(self.at(
                None,
                keys.0,
                format!("one of `{}` or `{}` is required", keys.0, keys.1),
            )),
            _ => Ok(()),
        }
    }

    /// Refuses `key` when it is given (at `v`): `message` says what to give instead.
    pub(super) fn refuse_given<T>(
        &self,
        v: &Option<Spanned<T>>,
        key: &str,
        message: &str,
    ) -> Result<(), ConfigError> {
        match v {
            Some(v) => Err(self.at(Some(v.span()), key, message.to_string())),
            None => Ok(()),
        }
    }
}
