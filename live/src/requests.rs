//! The services' requests and responses, as JSON: pure, so that whatever a
//! client sends is parsed here (and fuzzed) before anything reaches the
//! operator.
//!
//! | service | request | response |
//! |---|---|---|
//! | `/arm` | `{}` | `{"accepted": bool, "reason": string}` |
//! | `/stop` | `{}` | the same |
//! | `/mark` | `{"label": string}` | the same |

use serde::{Deserialize, Serialize};

/// The longest mark label taken, characters.
pub const MAX_LABEL_CHARS: usize = 200;

/// `/arm` and `/stop`'s request: an empty object.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Empty {}

/// `/mark`'s request.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Mark {
    label: String,
}

/// Every service's response.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Response {
    /// Whether the request was carried out.
    pub accepted: bool,
    /// What came of it, or why not.
    pub reason: String,
}

impl Response {
    /// Carried out.
    pub fn accepted(reason: impl Into<String>) -> Self {
        Self {
            accepted: true,
            reason: reason.into(),
        }
    }

    /// Refused.
    pub fn refused(reason: impl Into<String>) -> Self {
        Self {
            accepted: false,
            reason: reason.into(),
        }
    }

    /// As JSON.
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }
}

/// Why a request was not understood.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{service}: {why}; expected {expected}")]
pub struct BadRequest {
    /// The service.
    pub service: &'static str,
    /// What is wrong.
    pub why: String,
    /// What it takes.
    pub expected: &'static str,
}

/// The encodings a request may come in: JSON, as advertised.
fn check_encoding(
    service: &'static str,
    encoding: &str,
    expected: &'static str,
) -> Result<(), BadRequest> {
    if encoding == "json" {
        return Ok(());
    }
    Err(BadRequest {
        service,
        why: format!(
            "encoding {:?}",
            encoding.chars().take(40).collect::<String>()
        ),
        expected,
    })
}

/// `/arm` or `/stop`'s request: `{}` (an empty payload is taken as `{}`).
pub fn empty(service: &'static str, encoding: &str, payload: &[u8]) -> Result<(), BadRequest> {
    const EXPECTED: &str = "the JSON {}";
    check_encoding(service, encoding, EXPECTED)?;
    if payload.iter().all(u8::is_ascii_whitespace) {
        return Ok(());
    }
    serde_json::from_slice::<Empty>(payload)
        .map(drop)
        .map_err(|e| BadRequest {
            service,
            why: e.to_string(),
            expected: EXPECTED,
        })
}

/// `/mark`'s request: the label, trimmed, at most [`MAX_LABEL_CHARS`]
/// characters and not empty.
pub fn mark(encoding: &str, payload: &[u8]) -> Result<String, BadRequest> {
    const EXPECTED: &str = "the JSON {\"label\": string}, a label of 1 to 200 characters";
    check_encoding("/mark", encoding, EXPECTED)?;
    let bad = |why: String| BadRequest {
        service: "/mark",
        why,
        expected: EXPECTED,
    };
    let request: Mark = serde_json::from_slice(payload).map_err(|e| bad(e.to_string()))?;
    let label = request.label.trim();
    let chars = label.chars().count();
    if chars == 0 || chars > MAX_LABEL_CHARS {
        return Err(bad(format!("a label of {chars} characters")));
    }
    if label.chars().any(char::is_control) {
        return Err(bad("a label with control characters".into()));
    }
    Ok(label.to_string())
}

/// The JSON Schemas advertised with the services.
pub mod schema {
    /// `{}`.
    pub const EMPTY: &str = r#"{"type":"object","properties":{},"additionalProperties":false}"#;
    /// `{"label": string}`.
    pub const MARK: &str = r#"{"type":"object","properties":{"label":{"type":"string","minLength":1,"maxLength":200}},"required":["label"],"additionalProperties":false}"#;
    /// `{"accepted": bool, "reason": string}`.
    pub const RESPONSE: &str = r#"{"type":"object","properties":{"accepted":{"type":"boolean"},"reason":{"type":"string"}},"required":["accepted","reason"]}"#;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_and_bad_ones_say_why() {
        assert_eq!(empty("/arm", "json", b"{}"), Ok(()));
        assert_eq!(empty("/arm", "json", b""), Ok(()));
        let e = empty("/stop", "json", b"{\"now\": true}").unwrap_err();
        assert!(e.why.contains("unknown field"), "{e}");
        assert!(empty("/stop", "cbor", b"{}").is_err());
        assert_eq!(
            mark("json", br#"{"label": " trial 1 "}"#),
            Ok("trial 1".into())
        );
        for bad in [
            &br#"{"label": ""}"#[..],
            br#"{"label": 3}"#,
            br#"{}"#,
            b"garbage",
            br#"{"label": "a\nb"}"#,
        ] {
            assert!(
                mark("json", bad).is_err(),
                "{}",
                String::from_utf8_lossy(bad)
            );
        }
        let long = format!(r#"{{"label": "{}"}}"#, "x".repeat(MAX_LABEL_CHARS + 1));
        assert!(mark("json", long.as_bytes()).is_err());
    }

    #[test]
    fn the_schemas_are_json() {
        for s in [schema::EMPTY, schema::MARK, schema::RESPONSE] {
            serde_json::from_str::<serde_json::Value>(s).unwrap();
        }
        let r: Response = serde_json::from_slice(&Response::refused("no").to_json()).unwrap();
        assert_eq!(r, Response::refused("no"));
    }
}
