//! The payloads that cross zenoh, as bytes: scalar samples (JSON
//! `{"seq":N,"t_s":T,"value":V}` or 24 binary bytes: `seq` u64, `t_s` f64,
//! `value` f64, little-endian) and rig commands. Pure: no session, no
//! socket, so the fuzz targets and the no-network build reach them.

/// Decodes a scalar sample (JSON or binary) into `(seq, t_s, value)`.
pub fn decode_scalar(bytes: &[u8]) -> Result<(u64, f64, f64), String> {
    // JSON first: a 24-byte binary sample may well start with `{` (seq 123),
    // but it never parses as a JSON document.
    let v: serde_json::Value = match serde_json::from_slice(bytes) {
        Ok(v) => v,
        Err(_) if bytes.len() == 24 => {
            let u = |k: usize| u64::from_le_bytes(bytes[k..k + 8].try_into().unwrap_or([0; 8]));
            let (t, value) = (f64::from_bits(u(8)), f64::from_bits(u(16)));
            if !t.is_finite() || !value.is_finite() {
                return Err("non-finite value in a binary sample".into());
            }
            return Ok((u(0), t, value));
        }
        Err(e) => return Err(format!("neither JSON nor a 24-byte binary sample: {e}")),
    };
    let seq = v["seq"].as_u64().ok_or("missing integer `seq`")?;
    let t = v["t_s"].as_f64().ok_or("missing number `t_s`")?;
    let value = v["value"].as_f64().ok_or("missing number `value`")?;
    if !value.is_finite() || !t.is_finite() {
        return Err("non-finite value".into());
    }
    Ok((seq, t, value))
}

/// Encodes a scalar sample in binary.
pub fn encode_scalar_binary(seq: u64, t_s: f64, v: f64) -> [u8; 24] {
    let mut b = [0u8; 24];
    b[..8].copy_from_slice(&seq.to_le_bytes());
    b[8..16].copy_from_slice(&t_s.to_bits().to_le_bytes());
    b[16..].copy_from_slice(&v.to_bits().to_le_bytes());
    b
}

/// A measured floor acceleration that arrived over zenoh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredSample {
    /// Sensor 0..3.
    pub sensor: usize,
    pub seq: u64,
    pub t_s: f64,
    pub value_m_s2: f64,
}

/// The command a query asks for: `?cmd=arm`, or a payload `arm` or
/// `{"command":"arm"}`. Returns the wire code.
pub fn parse_command(parameter: Option<&str>, payload: Option<&[u8]>) -> Result<u8, String> {
    let name = match (parameter, payload) {
        (Some(p), _) => p.trim().to_string(),
        (None, Some(b)) => {
            let text = String::from_utf8_lossy(b).trim().to_string();
            match serde_json::from_str::<serde_json::Value>(&text) {
                Ok(v) => v["command"].as_str().map(str::to_string).ok_or("JSON payload without a string `command`")?,
                Err(_) => text,
            }
        }
        (None, None) => return Err("no command: use ?cmd=arm|start|stop|reset or a payload".into()),
    };
    crate::rig::controller::command_named(&name)
        .ok_or_else(|| format!("unknown command `{}`: expected arm, start, stop or reset", name.to_ascii_lowercase()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::mcap_rec::scalar_json;

    #[test]
    fn scalar_encodings_round_trip_and_bad_payloads_are_errors() {
        let mut s = String::new();
        scalar_json(&mut s, 42, 0.042, -1.25);
        assert_eq!(s, r#"{"seq":42,"t_s":0.042,"value":-1.25}"#);
        assert_eq!(decode_scalar(s.as_bytes()), Ok((42, 0.042, -1.25)));
        assert_eq!(decode_scalar(&encode_scalar_binary(7, 1.5, 3.25)), Ok((7, 1.5, 3.25)));
        // Regression: seq 123 makes the binary sample start with `{`.
        assert_eq!(decode_scalar(&encode_scalar_binary(123, 0.123, -1.0)), Ok((123, 0.123, -1.0)));
        assert!(decode_scalar(b"{\"seq\":1}").is_err());
        assert!(decode_scalar(b"garbage").is_err());
    }
}
