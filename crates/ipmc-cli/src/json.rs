//! Values for `--json` output.

/// `v` as JSON, `null` when it is not finite.
pub(crate) fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}
