//! Floats through JSON: serde_json writes NaN and ±∞ as `null`; a reader must not refuse the
//! record of a run that met a non-finite value, so `null` reads back as NaN.

use serde::Deserialize;

/// `#[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]` on an `f64` field:
/// a number as usual, `null` as NaN.
pub fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    #[derive(serde::Deserialize)]
    struct Row {
        #[serde(deserialize_with = "super::nan_if_null")]
        x: f64,
    }

    #[test]
    fn null_reads_as_nan_and_numbers_as_themselves() {
        let nan: Row = serde_json::from_str(r#"{"x": null}"#).unwrap();
        assert!(nan.x.is_nan());
        let one: Row = serde_json::from_str(r#"{"x": 1.5}"#).unwrap();
        assert_eq!(one.x, 1.5);
        assert!(serde_json::from_str::<Row>(r#"{"x": "1.5"}"#).is_err());
    }
}
