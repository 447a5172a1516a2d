//! Small, allocation-free validation rules shared by every message's `validate()`.

use super::{ValidationError, SPEED_LIMIT_MPS, WORKSPACE_LIMIT_M};

/// `Err(field: rule)` unless `ok`.
pub(crate) fn require(ok: bool, field: &'static str, rule: &'static str) -> Result<(), ValidationError> {
    if ok {
        Ok(())
    } else {
        Err(ValidationError { field, rule })
    }
}

/// A finite value in `lo..=hi`. NaN fails both comparisons, so it is caught by the range test
/// too, but it gets its own message because "not finite" is the more useful diagnosis.
pub(crate) fn in_range(
    value: f64,
    lo: f64,
    hi: f64,
    field: &'static str,
    rule: &'static str,
) -> Result<(), ValidationError> {
    require(value.is_finite(), field, "must be finite")?;
    require((lo..=hi).contains(&value), field, rule)
}

/// Every component finite and within `±max_abs`. `fields` names each component so the error
/// points at the one that failed.
pub(crate) fn vec3(
    v: &[f64; 3],
    max_abs: f64,
    fields: [&'static str; 3],
    rule: &'static str,
) -> Result<(), ValidationError> {
    for (x, field) in v.iter().zip(fields) {
        in_range(*x, -max_abs, max_abs, field, rule)?;
    }
    Ok(())
}

/// A `u32` code that `decode` recognises.
pub(crate) fn code<E>(raw: u32, decode: fn(u32) -> Option<E>, field: &'static str) -> Result<(), ValidationError> {
    require(decode(raw).is_some(), field, "unknown code")
}

/// Reserved fields exist only to make padding explicit; they must be zero so a future version
/// can give them a meaning without old readers misreading garbage.
pub(crate) fn reserved(value: u32, field: &'static str) -> Result<(), ValidationError> {
    require(value == 0, field, "reserved, must be 0")
}

/// `position_m` within ±[`WORKSPACE_LIMIT_M`] and `velocity_mps` within ±[`SPEED_LIMIT_MPS`]
/// on every axis: the pair every tracked point (trocar, master handle) carries.
pub(crate) fn position_and_velocity(position_m: &[f64; 3], velocity_mps: &[f64; 3]) -> Result<(), ValidationError> {
    vec3(
        position_m,
        WORKSPACE_LIMIT_M,
        ["position_m[0]", "position_m[1]", "position_m[2]"],
        "must be within ±3 m",
    )?;
    vec3(
        velocity_mps,
        SPEED_LIMIT_MPS,
        ["velocity_mps[0]", "velocity_mps[1]", "velocity_mps[2]"],
        "must be within ±5 m/s",
    )
}
