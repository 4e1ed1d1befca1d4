//! Values for `--json` output.

/// `v` as JSON, `null` when it is not finite.
pub(crate) fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

/// A library summary as JSON (its `Serialize`; non-finite numbers become `null`).
pub(crate) fn to_value<T: serde::Serialize>(
    value: &T,
) -> Result<serde_json::Value, crate::CliError> {
    serde_json::to_value(value)
        .map_err(|e| crate::CliError::Message(format!("--json: cannot serialize the summary: {e}")))
}

/// The fields of several JSON objects in one object (later fields replace earlier ones).
pub(crate) fn merged(parts: &[serde_json::Value]) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for part in parts {
        if let serde_json::Value::Object(fields) = part {
            out.extend(fields.clone());
        }
    }
    serde_json::Value::Object(out)
}

/// The fields `keys` of a JSON object (those it has), in one object.
pub(crate) fn pick(value: &serde_json::Value, keys: &[&str]) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for key in keys {
        if let Some(v) = value.get(*key) {
            out.insert((*key).to_owned(), v.clone());
        }
    }
    serde_json::Value::Object(out)
}
