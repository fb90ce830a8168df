//! Every message of the libqi 4.0.3 captures (tests/data/captures/*.json, copied
//! from the project's shared capture set) must:
//! - frame identically when the stream is fed in arbitrary chunks,
//! - decode to exactly the value text the capture's annotation shows (the
//!   annotations were produced by an independent Python decoder; this test
//!   renders our decoded values in the same notation),
//! - re-encode to the same body bytes (every encoding in the captures is canonical).

use naoforce_transport::capabilities::CapabilityMap;
use naoforce_transport::frame::{FrameDecoder, FrameError, Header, MessageType};
use naoforce_transport::meta::{META_OBJECT_SIGNATURE, MetaObject};
use naoforce_transport::signature::Signature;
use naoforce_transport::value::{self, CodecOptions, Value};
use serde_json::Value as Json;
use std::collections::HashMap;
use std::path::PathBuf;

fn captures() -> Vec<(String, Json)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/captures");
    let mut out = Vec::new();
    let mut entries: Vec<_> = std::fs::read_dir(&dir)
        .expect("capture dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    entries.sort();
    for p in entries {
        let text = std::fs::read_to_string(&p).expect("read capture");
        let json: Json = serde_json::from_str(&text).expect("parse capture");
        out.push((p.file_stem().unwrap().to_string_lossy().into_owned(), json));
    }
    assert_eq!(out.len(), 13, "expected the 13 capture files");
    out
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

// ---------------------------------------------------------------- rendering
// The notation of the capture annotations: m<sig>:value, "strings", True/False,
// Python float repr, Name{field=value} for annotated structs, ...

fn py_float(x: f64) -> String {
    if x.is_nan() {
        return "nan".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf".into() } else { "-inf".into() };
    }
    if x == 0.0 {
        return if x.is_sign_negative() {
            "-0.0".into()
        } else {
            "0.0".into()
        };
    }
    // Shortest round-trip digits and decimal exponent.
    let e = format!("{:e}", x);
    let (mant, exp) = e.split_once('e').unwrap();
    let exp: i32 = exp.parse().unwrap();
    let neg = mant.starts_with('-');
    let digits: String = mant.chars().filter(|c| c.is_ascii_digit()).collect();
    let sign = if neg { "-" } else { "" };
    if !(-4..16).contains(&exp) {
        let m = if digits.len() > 1 {
            format!("{}.{}", &digits[..1], &digits[1..])
        } else {
            digits.clone()
        };
        let es = if exp < 0 { '-' } else { '+' };
        return format!("{sign}{m}e{es}{:02}", exp.abs());
    }
    let s = if exp >= 0 {
        let int_len = exp as usize + 1;
        if digits.len() <= int_len {
            format!("{}{}.0", digits, "0".repeat(int_len - digits.len()))
        } else {
            format!("{}.{}", &digits[..int_len], &digits[int_len..])
        }
    } else {
        format!("0.{}{}", "0".repeat((-exp - 1) as usize), digits)
    };
    format!("{sign}{s}")
}

fn py_str(b: &[u8]) -> String {
    match std::str::from_utf8(b) {
        Ok(s) => format!(
            "\"{}\"",
            s.replace('\\', "\\\\")
                .replace('"', "\\\"")
                .replace('\n', "\\n")
                .replace('\t', "\\t")
        ),
        Err(_) => py_bytes(b),
    }
}

fn py_bytes(b: &[u8]) -> String {
    let hex: String = b.iter().take(32).map(|x| format!("{x:02x}")).collect();
    format!("bytes({}):{}", b.len(), hex)
}

fn render(sig: &Signature, v: &Value) -> String {
    match (sig, v) {
        (Signature::Annotated { inner, .. }, v) => render(inner, v),
        (_, Value::Dynamic(d)) => match &d.signature {
            None => "m<''>".into(),
            Some(s) => format!("m<{}>:{}", s, render(s, &d.value)),
        },
        (_, Value::Void) => "void".into(),
        (_, Value::Bool(b)) => if *b { "True" } else { "False" }.into(),
        (_, Value::Int8(x)) => x.to_string(),
        (_, Value::UInt8(x)) => x.to_string(),
        (_, Value::Int16(x)) => x.to_string(),
        (_, Value::UInt16(x)) => x.to_string(),
        (_, Value::Int32(x)) => x.to_string(),
        (_, Value::UInt32(x)) => x.to_string(),
        (_, Value::Int64(x)) => x.to_string(),
        (_, Value::UInt64(x)) => x.to_string(),
        (_, Value::Float(x)) => py_float(f64::from(*x)),
        (_, Value::Double(x)) => py_float(*x),
        (_, Value::String(s)) => py_str(s),
        (_, Value::Raw(r)) => py_bytes(r),
        (Signature::List(e) | Signature::VarArgs(e), Value::List(items)) => format!(
            "[{}]",
            items
                .iter()
                .map(|x| render(e, x))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        (Signature::Map(k, vs), Value::Map(items)) => format!(
            "{{{}}}",
            items
                .iter()
                .map(|(a, b)| format!("{}: {}", render(k, a), render(vs, b)))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        (Signature::Tuple { elements, .. }, Value::Tuple(items)) => match sig.field_names() {
            Some(fields) => format!(
                "{}{{{}}}",
                sig.struct_name().unwrap_or(""),
                fields
                    .iter()
                    .zip(elements.iter().zip(items))
                    .map(|(f, (s, x))| format!("{}={}", f, render(s, x)))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            None => format!(
                "({})",
                elements
                    .iter()
                    .zip(items)
                    .map(|(s, x)| render(s, x))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        },
        (Signature::Optional(inner), Value::Optional(o)) => match o {
            None => "None".into(),
            Some(x) => format!("Some({})", render(inner, x)),
        },
        (_, Value::Object(o)) => {
            let methods = o
                .meta_object
                .as_ref()
                .map(|m| m.methods.len().to_string())
                .unwrap_or_else(|| "?".into());
            let uid = o
                .uid
                .map(|u| u.iter().map(|b| format!("{b:02x}")).collect::<String>())
                .unwrap_or_else(|| "None".into());
            format!(
                "Object{{service={}, object={}, methods={}, uid={}}}",
                o.service, o.object, methods, uid
            )
        }
        (s, v) => panic!("value {v:?} does not match signature {s}"),
    }
}

fn limit(s: String) -> String {
    let n = s.chars().count();
    if n > 600 {
        let head: String = s.chars().take(600).collect();
        format!("{head}...({n} chars)")
    } else {
        s
    }
}

// ------------------------------------------------------------ connection state

const SD_ACTIONS: &[(u32, &str, &str, &str)] = &[
    (100, "service", "(s)", SERVICE_INFO),
    (
        101,
        "services",
        "()",
        "[(sIsI[s]ss)<ServiceInfo,name,serviceId,machineId,processId,endpoints,sessionId,objectUid>]",
    ),
    (108, "machineId", "()", "s"),
];
const SERVICE_INFO: &str =
    "(sIsI[s]ss)<ServiceInfo,name,serviceId,machineId,processId,endpoints,sessionId,objectUid>";

#[derive(Default)]
struct Conn {
    caps: HashMap<&'static str, CapabilityMap>,
    objects: HashMap<(u32, u32), MetaObject>,
}

impl Conn {
    fn opts(&self) -> CodecOptions {
        let c = self.caps.get("C2S").cloned().unwrap_or_default();
        let s = self.caps.get("S2C").cloned().unwrap_or_default();
        c.codec_options(&s)
    }

    /// (name, params, return) of a method.
    fn method(&self, svc: u32, obj: u32, act: u32) -> Option<(String, String, String)> {
        if svc == 0 {
            return (act == 8).then(|| ("authenticate".into(), "{sm}".into(), "{sm}".into()));
        }
        if let Some(m) = self
            .objects
            .get(&(svc, obj))
            .and_then(|mo| mo.method_by_uid(act))
        {
            return Some((
                m.name.clone(),
                m.parameters_signature.clone(),
                m.return_signature.clone(),
            ));
        }
        let std: &[(u32, &str, &str, &str)] = &[
            (0, "registerEvent", "(IIL)", "L"),
            (1, "unregisterEvent", "(IIL)", "v"),
            (2, "metaObject", "(I)", META_OBJECT_SIGNATURE),
            (3, "terminate", "(I)", "v"),
            (5, "property", "(m)", "m"),
            (6, "setProperty", "(mm)", "v"),
            (7, "properties", "()", "[s]"),
            (8, "registerEventWithSignature", "(IILs)", "L"),
        ];
        let table: Vec<_> = if (svc, obj) == (1, 1) {
            std.iter().chain(SD_ACTIONS).collect()
        } else {
            std.iter().collect()
        };
        table
            .into_iter()
            .find(|(a, ..)| *a == act)
            .map(|(_, n, p, r)| (n.to_string(), p.to_string(), r.to_string()))
    }

    fn signal(&self, svc: u32, obj: u32, act: u32) -> Option<String> {
        if let Some(s) = self
            .objects
            .get(&(svc, obj))
            .and_then(|mo| mo.signal_by_uid(act))
        {
            return Some(s.signature.clone());
        }
        ((svc, obj) == (1, 1) && (act == 106 || act == 107)).then(|| "(Is)".to_string())
    }
}

struct Checked {
    messages: usize,
    values: usize,
    reencoded: usize,
}

fn check_capture(name: &str, cap: &Json) -> Checked {
    let msgs = cap["messages"].as_array().expect("messages");
    let mut conns: HashMap<u64, Conn> = HashMap::new();
    let mut checked = Checked {
        messages: 0,
        values: 0,
        reencoded: 0,
    };
    for (i, m) in msgs.iter().enumerate() {
        let ctx = format!("{name} #{i}");
        let bytes = unhex(m["hex"].as_str().unwrap());
        let conn = conns.entry(m["conn"].as_u64().unwrap()).or_default();
        let dir: &'static str = if m["dir"] == "C2S" { "C2S" } else { "S2C" };
        if m.get("incomplete").is_some() {
            // The deliberately broken tail of capture 13: a byte-swapped magic.
            let mut d = FrameDecoder::default();
            d.extend(&bytes);
            assert!(
                matches!(d.decode_next(), Err(FrameError::BadMagic { .. })),
                "{ctx}: incomplete/broken tail must be a bad magic"
            );
            continue;
        }
        // Header fields.
        let h = &m["header"];
        let mut arr = [0u8; 28];
        arr.copy_from_slice(&bytes[..28]);
        let header = Header::from_bytes(&arr).unwrap();
        assert_eq!(header.id as u64, h["id"].as_u64().unwrap(), "{ctx}");
        assert_eq!(header.size as u64, h["size"].as_u64().unwrap(), "{ctx}");
        assert_eq!(
            header.ty.as_u8() as u64,
            h["type"].as_u64().unwrap(),
            "{ctx}"
        );
        assert_eq!(header.flags.0 as u64, h["flags"].as_u64().unwrap(), "{ctx}");
        assert_eq!(
            header.version as u64,
            h["version"].as_u64().unwrap(),
            "{ctx}"
        );
        let a = header.address;
        assert_eq!(
            (a.service as u64, a.object as u64, a.action as u64),
            (
                h["service"].as_u64().unwrap(),
                h["object"].as_u64().unwrap(),
                h["action"].as_u64().unwrap()
            ),
            "{ctx}"
        );
        let body = &bytes[28..];
        assert_eq!(body.len(), header.size as usize, "{ctx}");
        checked.messages += 1;

        // Which signature the body has (same rules as the capture decoder).
        let (svc, obj, act) = (a.service, a.object, a.action);
        let dynamic = header.flags.0 & 1 != 0;
        let mut meth = None;
        let sig: Option<String> = match header.ty {
            MessageType::Call | MessageType::Post => {
                meth = conn.method(svc, obj, act);
                let s = meth.as_ref().map(|m| m.1.clone()).or_else(|| {
                    (header.ty == MessageType::Post)
                        .then(|| conn.signal(svc, obj, act))
                        .flatten()
                });
                if dynamic { Some("m".into()) } else { s }
            }
            MessageType::Reply => {
                meth = conn.method(svc, obj, act);
                let s = meth.as_ref().map(|m| m.2.clone());
                if dynamic { Some("m".into()) } else { s }
            }
            MessageType::Error => Some("m".into()),
            MessageType::Event => {
                let s = conn.signal(svc, obj, act);
                if dynamic { Some("m".into()) } else { s }
            }
            MessageType::Capability => Some("{sm}".into()),
            MessageType::Cancel => Some("I".into()),
            MessageType::Canceled => Some(String::new()),
            _ => None,
        };
        let expected = m["value"].as_str();
        let expect_error = m["error"].is_string();
        let opts = conn.opts();
        let Some(sig) = sig else {
            assert!(
                body.is_empty(),
                "{ctx}: unknown signature for a non-empty body"
            );
            assert_eq!(
                expected,
                Some("(empty payload; target method unknown)"),
                "{ctx}"
            );
            continue;
        };
        if sig.is_empty() {
            assert!(body.is_empty(), "{ctx}");
            assert_eq!(expected, Some("(empty payload)"), "{ctx}");
            continue;
        }
        let parsed = Signature::parse(&sig).unwrap_or_else(|e| panic!("{ctx}: {e}"));
        let decoded = value::decode(&parsed, body, &opts);
        if expect_error {
            assert!(
                decoded.is_err(),
                "{ctx}: malformed on purpose, must not decode"
            );
            continue;
        }
        let v = decoded.unwrap_or_else(|e| panic!("{ctx}: decode as {sig}: {e}"));
        assert_eq!(Some(limit(render(&parsed, &v)).as_str()), expected, "{ctx}");
        checked.values += 1;
        let re = value::encode_to_vec(&parsed, &v, &opts).unwrap();
        assert_eq!(re, body, "{ctx}: re-encoding differs");
        checked.reencoded += 1;

        // State updates.
        if (svc == 0 && act == 8 && matches!(header.ty, MessageType::Call | MessageType::Reply))
            || header.ty == MessageType::Capability
        {
            let map = CapabilityMap::decode(body).unwrap();
            assert_eq!(
                map.encode().unwrap(),
                body,
                "{ctx}: capability map re-encoding"
            );
            conn.caps.entry(dir).or_default().merge(&map);
        }
        if header.ty == MessageType::Reply
            && let Some((mname, _, ret)) = &meth
        {
            if mname == "metaObject" {
                let mo = MetaObject::decode(body, &opts).unwrap();
                assert_eq!(mo.encode().unwrap(), body, "{ctx}: metaObject re-encoding");
                conn.objects.insert((svc, obj), mo);
            } else if ret == "o"
                && let Value::Object(o) = &v
                && let Some(mo) = &o.meta_object
            {
                conn.objects.insert((o.service, o.object), mo.clone());
            }
        }
    }
    checked
}

#[test]
fn every_capture_message_decodes_to_its_annotation_and_reencodes() {
    let mut total = (0, 0, 0);
    for (name, cap) in captures() {
        assert_eq!(cap["decode_errors"], 0, "{name}");
        let c = check_capture(&name, &cap);
        assert!(c.messages > 0, "{name}: no messages checked");
        total.0 += c.messages;
        total.1 += c.values;
        total.2 += c.reencoded;
    }
    // Every message with a decodable body was compared and re-encoded.
    assert!(total.0 > 200, "only {} messages", total.0);
    assert_eq!(total.1, total.2);
    eprintln!(
        "captures: {} messages, {} values compared, {} re-encoded",
        total.0, total.1, total.2
    );
}

/// One direction of a connection: concatenated bytes and the individual messages.
type Stream = (Vec<u8>, Vec<Vec<u8>>);

/// Feeds each direction of each connection through the FrameDecoder in chunks
/// of several sizes; the messages must be exactly those of the capture.
#[test]
fn capture_streams_frame_identically_in_any_chunking() {
    for (name, cap) in captures() {
        let mut streams: HashMap<(u64, String), Stream> = HashMap::new();
        for m in cap["messages"].as_array().unwrap() {
            let bytes = unhex(m["hex"].as_str().unwrap());
            let key = (
                m["conn"].as_u64().unwrap(),
                m["dir"].as_str().unwrap().to_string(),
            );
            let e = streams.entry(key).or_default();
            e.0.extend_from_slice(&bytes);
            e.1.push(bytes);
        }
        // Streams are stored in arrival order; within a direction the capture
        // keeps stream order, so concatenation reproduces the TCP stream.
        for ((conn, dir), (stream, expected)) in streams {
            for chunk in [1usize, 3, 7, 28, 29, 1000, usize::MAX] {
                let mut d = FrameDecoder::default();
                let mut got: Vec<Vec<u8>> = Vec::new();
                let mut fatal = false;
                for part in stream.chunks(chunk.min(stream.len()).max(1)) {
                    d.extend(part);
                    loop {
                        match d.decode_next() {
                            Ok(Some(msg)) => got.push(msg.to_bytes().unwrap()),
                            Ok(None) => break,
                            Err(FrameError::UnsupportedVersion { header }) => {
                                // Version-1 message of capture 13: reproduce it for comparison.
                                let mut raw = header.to_bytes().to_vec();
                                let orig = expected
                                    .iter()
                                    .find(|e| {
                                        e.len() >= 28
                                            && e[4..8] == header.id.to_le_bytes()
                                            && e[12] == 1
                                    })
                                    .unwrap();
                                raw.extend_from_slice(&orig[28..]);
                                got.push(raw);
                            }
                            Err(FrameError::BadMagic { .. }) => {
                                fatal = true;
                                break;
                            }
                            Err(e) => panic!("{name} {conn} {dir}: {e}"),
                        }
                    }
                    if fatal {
                        break;
                    }
                }
                let complete: Vec<_> = expected
                    .iter()
                    .filter(|e| e.get(..4) == Some(&[0x42, 0xde, 0xad, 0x42][..]))
                    .cloned()
                    .collect();
                assert_eq!(got, complete, "{name} conn {conn} {dir} chunk {chunk}");
                assert_eq!(fatal, complete.len() != expected.len(), "{name} {dir}");
            }
        }
    }
}
