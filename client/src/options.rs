//! Numeric command-line options: every float option goes through one of these parsers, so
//! `nan`, `inf` and (where meaningless) negative or zero values are refused by clap with the
//! option named, before anything runs.

use std::time::Duration;

/// A finite number (any sign).
pub fn finite(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if !value.is_finite() {
        return Err(format!("`{}` is not a finite number", excerpt(text)));
    }
    Ok(value)
}

/// A finite number > 0.
pub fn positive(text: &str) -> Result<f64, String> {
    let value = finite(text)?;
    if value <= 0.0 {
        return Err(format!("{value} is invalid, expected a finite number > 0"));
    }
    Ok(value)
}

/// A finite number >= 0.
pub fn non_negative(text: &str) -> Result<f64, String> {
    let value = finite(text)?;
    if value < 0.0 {
        return Err(format!("{value} is invalid, expected a finite number >= 0"));
    }
    Ok(value)
}

/// A number > 0, or `inf` for "no limit" (torque limits, whose wire value `inf` means none).
pub fn positive_or_inf(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if value.is_nan() || value <= 0.0 {
        return Err(format!(
            "`{}` is invalid, expected a number > 0 or inf (no limit)",
            excerpt(text)
        ));
    }
    Ok(value)
}

/// A time span: `10s`, `500ms`, `2m` or `1.5` (seconds); finite, >= 0 and representable.
pub fn duration(text: &str) -> Result<Duration, String> {
    let text = text.trim();
    let (number_text, scale) = if let Some(ms) = text.strip_suffix("ms") {
        (ms, 1e-3)
    } else if let Some(s) = text.strip_suffix('s') {
        (s, 1.0)
    } else if let Some(m) = text.strip_suffix('m') {
        (m, 60.0)
    } else {
        (text, 1.0)
    };
    let value: f64 = number_text.trim().parse().map_err(|_| {
        format!(
            "`{}` is not a duration (examples: 10s, 500ms, 2m)",
            excerpt(text)
        )
    })?;
    if !(value.is_finite() && value >= 0.0) {
        return Err(format!("`{}` must be a finite time >= 0", excerpt(text)));
    }
    Duration::try_from_secs_f64(value * scale)
        .map_err(|_| format!("`{}` is too long a time", excerpt(text)))
}

fn number(text: &str) -> Result<f64, String> {
    text.trim()
        .parse()
        .map_err(|_| format!("`{}` is not a number", excerpt(text)))
}

fn excerpt(text: &str) -> String {
    crate::input::excerpt(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_and_meaningless_values_are_refused() {
        assert_eq!(finite("-1.5"), Ok(-1.5));
        assert_eq!(finite("nan"), Err("`nan` is not a finite number".into()));
        assert_eq!(finite("-inf"), Err("`-inf` is not a finite number".into()));
        assert_eq!(
            finite("1e999"),
            Err("`1e999` is not a finite number".into())
        );
        assert_eq!(finite("x"), Err("`x` is not a number".into()));
        assert_eq!(positive("2"), Ok(2.0));
        assert_eq!(
            positive("0"),
            Err("0 is invalid, expected a finite number > 0".into())
        );
        assert_eq!(
            positive("-3"),
            Err("-3 is invalid, expected a finite number > 0".into())
        );
        assert_eq!(non_negative("0"), Ok(0.0));
        assert_eq!(
            non_negative("-0.1"),
            Err("-0.1 is invalid, expected a finite number >= 0".into())
        );
        assert_eq!(positive_or_inf("inf"), Ok(f64::INFINITY));
        assert_eq!(
            positive_or_inf("NaN"),
            Err("`NaN` is invalid, expected a number > 0 or inf (no limit)".into())
        );
    }

    #[test]
    fn durations_are_bounded() {
        assert_eq!(duration("500ms"), Ok(Duration::from_millis(500)));
        assert_eq!(duration("2m"), Ok(Duration::from_secs(120)));
        assert_eq!(
            duration("nan"),
            Err("`nan` must be a finite time >= 0".into())
        );
        assert_eq!(duration("1e300"), Err("`1e300` is too long a time".into()));
        assert_eq!(
            duration(&format!("1{}", "0".repeat(300))),
            Err(format!("`1{}…` is too long a time", "0".repeat(39)))
        );
    }
}
