//! JSON into an operation's request types: the same parsing (and the same
//! 400 answers) for a REST body, a WebSocket command's fields and the body
//! an OPC UA method's arguments make.

use serde::de::DeserializeOwned;

use super::error::ApiError;

/// Parses a JSON document into `T` (400 with the reason otherwise).
pub fn parse<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(ApiError::bad_request(
            "invalid_json",
            "the body is empty; send a JSON object",
        ));
    }
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let v = serde_path_to_error(&mut de)?;
    de.end()
        .map_err(|e| ApiError::bad_request("invalid_json", format!("trailing data: {e}")))?;
    Ok(v)
}

fn serde_path_to_error<'de, T: DeserializeOwned>(
    de: &mut serde_json::Deserializer<serde_json::de::SliceRead<'de>>,
) -> Result<T, ApiError> {
    T::deserialize(de).map_err(|e| {
        use serde_json::error::Category;
        let code = match e.classify() {
            Category::Data => "invalid_body",
            _ => "invalid_json",
        };
        ApiError::bad_request(code, e.to_string())
    })
}

/// Converts a JSON value (a WebSocket command's fields) into `T`, as [`parse`].
pub fn from_value<T: DeserializeOwned>(v: serde_json::Value) -> Result<T, ApiError> {
    serde_json::from_value(v).map_err(|e| ApiError::bad_request("invalid_body", e.to_string()))
}
