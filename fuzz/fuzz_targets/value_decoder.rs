//! Fuzz the signature parser and the value decoder: the input is
//! `signature NUL body`. Any accepted signature must print back to itself;
//! decoding must never panic; a decoded value (without object references,
//! whose metaObject strings are decoded lossily) must re-encode to exactly
//! the input body.
#![no_main]

use libfuzzer_sys::fuzz_target;
use naoforce_transport::signature::Signature;
use naoforce_transport::value::{self, CodecOptions};

fuzz_target!(|data: &[u8]| {
    let (sig_bytes, body) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (&b"m"[..], data),
    };
    let Ok(sig) = Signature::parse_bytes(sig_bytes, 32) else {
        return;
    };
    assert_eq!(sig.to_string().as_bytes(), sig_bytes, "signature must print back");
    for opts in [
        CodecOptions::default(),
        CodecOptions {
            object_ptr_uid: false,
            metaobject_cache: true,
            ..CodecOptions::default()
        },
    ] {
        if let Ok(v) = value::decode(&sig, body, &opts)
            && !data.contains(&b'o')
        {
            let re = value::encode_to_vec(&sig, &v, &opts).expect("re-encode");
            assert_eq!(re, body, "decode→encode must reproduce the body");
        }
    }
});
