//! `headctl msg encode|decode`: message values ↔ CDR bytes, for scripts and wire-exactness tests.

use std::io::{BufRead, Write};

use anyhow::{bail, Context, Result};
use clap::Subcommand;

use crate::types;

#[derive(Debug, Subcommand)]
pub enum MsgCommand {
    /// Read JSON lines `{"type": "geometry_msgs/msg/Pose", "value": {...}}` on stdin and print, for each,
    /// one line: the CDR bytes (encapsulation header included) as lowercase hex, or `error: <why>`.
    /// Exit status 1 when any line failed (every line is still answered, in order).
    Encode {
        /// Set Unitree's CRC of unitree_hg LowCmd / LowState values before encoding (the `crc` given is replaced).
        #[arg(long)]
        seal: bool,
    },
    /// Print the message in HEX (CDR with its 4-byte header) as one JSON line. Without HEX, decode every
    /// hex line of stdin.
    Decode {
        /// Message type, e.g. geometry_msgs/msg/Pose.
        type_name: String,
        /// The bytes as hex (whitespace ignored).
        hex: Option<String>,
    },
}

pub fn run(cmd: MsgCommand) -> Result<i32> {
    match cmd {
        MsgCommand::Encode { seal } => {
            encode_lines(std::io::stdin().lock(), &mut std::io::stdout().lock(), seal)
        }
        MsgCommand::Decode { type_name, hex } => {
            let ty = types::lookup(&type_name)?;
            let mut out = std::io::stdout().lock();
            match hex {
                Some(hex) => {
                    let json = ty.cdr_to_json(&from_hex(&hex)?)?;
                    writeln!(out, "{json}")?;
                    Ok(0)
                }
                None => {
                    let mut failed = false;
                    for line in std::io::stdin().lock().lines() {
                        let line = line?;
                        if line.trim().is_empty() {
                            continue;
                        }
                        match from_hex(&line).and_then(|b| ty.cdr_to_json(&b)) {
                            Ok(json) => writeln!(out, "{json}")?,
                            Err(e) => {
                                failed = true;
                                writeln!(out, "error: {e:#}")?
                            }
                        }
                        out.flush()?;
                    }
                    Ok(i32::from(failed))
                }
            }
        }
    }
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct EncodeRequest {
    #[serde(rename = "type")]
    type_name: String,
    #[serde(default)]
    value: serde_json::Value,
}

/// One answer line per input line; flushed after each so a caller can drive it as a co-process.
pub fn encode_lines(input: impl BufRead, out: &mut impl Write, seal: bool) -> Result<i32> {
    let mut failed = false;
    for line in input.lines() {
        let line = line.context("reading stdin")?;
        if line.trim().is_empty() {
            continue;
        }
        match encode_one(&line, seal) {
            Ok(bytes) => writeln!(out, "{}", to_hex(&bytes))?,
            Err(e) => {
                failed = true;
                writeln!(out, "error: {e}")?
            }
        }
        out.flush()?;
    }
    Ok(i32::from(failed))
}

fn encode_one(line: &str, seal: bool) -> Result<Vec<u8>> {
    let req: EncodeRequest =
        serde_json::from_str(line).context("not a JSON object {\"type\": ..., \"value\": ...}")?;
    let ty = types::lookup(&req.type_name)?;
    let value = if req.value.is_null() {
        serde_json::json!({})
    } else {
        req.value
    };
    if !seal {
        return Ok(ty.json_to_cdr(value)?);
    }
    // Check the value against the type first (errors name the field), then seal the typed message.
    ty.json_to_cdr(value.clone())?;
    use msgs::unitree_hg::msg::{LowCmd, LowState};
    let name = msgs::canonical_type_name(&req.type_name).unwrap_or_default();
    let bytes = match name.as_str() {
        "unitree_hg/msg/LowCmd" => {
            let mut m: LowCmd = serde_json::from_value(value)?;
            m.seal();
            msgs::cdr::to_bytes(&m)?
        }
        "unitree_hg/msg/LowState" => {
            let mut m: LowState = serde_json::from_value(value)?;
            m.seal();
            msgs::cdr::to_bytes(&m)?
        }
        other => bail!(
            "--seal: {other} carries no Unitree CRC (only unitree_hg/msg/LowCmd and LowState do)"
        ),
    };
    Ok(bytes)
}

pub fn to_hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    bytes
        .iter()
        .fold(String::with_capacity(bytes.len() * 2), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

pub fn from_hex(text: &str) -> Result<Vec<u8>> {
    let digits: Vec<u8> = text.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
    if !digits.len().is_multiple_of(2) {
        bail!("hex text has an odd number of digits ({})", digits.len());
    }
    digits
        .chunks(2)
        .enumerate()
        .map(|(i, pair)| {
            let s = std::str::from_utf8(pair).unwrap_or("??");
            u8::from_str_radix(s, 16)
                .with_context(|| format!("not a hex byte at offset {}: '{s}'", i * 2))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(input: &str) -> (String, i32) {
        let mut out = Vec::new();
        let code = encode_lines(input.as_bytes(), &mut out, false).unwrap();
        (String::from_utf8(out).unwrap(), code)
    }

    #[test]
    fn known_pose_gives_known_bytes() {
        let (out, code) = encode(
            r#"{"type": "geometry_msgs/msg/Pose", "value": {"position": {"x": 1.0, "y": 2.0, "z": 3.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}"#,
        );
        assert_eq!(code, 0);
        let expected = concat!(
            "00010000",
            "000000000000f03f",
            "0000000000000040",
            "0000000000000840",
            "0000000000000000",
            "0000000000000000",
            "0000000000000000",
            "000000000000f03f",
            "\n"
        );
        assert_eq!(out, expected);
    }

    #[test]
    fn strings_are_length_prefixed_and_nul_terminated() {
        let (out, _) = encode(r#"{"type": "std_msgs/String", "value": {"data": "hi"}}"#);
        assert_eq!(out.trim(), "00010000030000006869".to_owned() + "00");
    }

    #[test]
    fn each_line_gets_an_answer_and_errors_name_the_field() {
        let (out, code) = encode(concat!(
            r#"{"type": "geometry_msgs/msg/PoseStamped", "value": {"pose": {"orientation": {"w": "a"}}}}"#,
            "\n",
            r#"{"type": "std_msgs/msg/Bool", "value": {"data": true}}"#,
            "\n",
            r#"{"type": "no_msgs/msg/X", "value": {}}"#,
            "\nnot json\n"
        ));
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(
            lines[0],
            "error: pose.orientation.w: invalid type: string \"a\", expected f64"
        );
        assert_eq!(lines[1], "0001000001");
        assert!(
            lines[2].starts_with("error: unknown message type 'no_msgs/msg/X'"),
            "{}",
            lines[2]
        );
        assert!(
            lines[3].starts_with("error: not a JSON object"),
            "{}",
            lines[3]
        );
        assert_eq!(code, 1);
    }

    #[test]
    fn hex_round_trips_and_rejects_garbage() {
        assert_eq!(from_hex("00 01 ff").unwrap(), vec![0, 1, 255]);
        assert_eq!(to_hex(&[0, 1, 255]), "0001ff");
        assert!(from_hex("0").is_err());
        assert!(from_hex("zz").unwrap_err().to_string().contains("offset 0"));
    }
}
