//! Fuzz the framing layer and the payload decoders behind it: arbitrary bytes,
//! fed in chunks whose size comes from the first input byte, through
//! `FrameDecoder` (small body cap), and every complete message's body into
//! the dynamic, capability-map and metaObject decoders. Nothing may panic;
//! a decoded message's payload length must equal its header size.
#![no_main]

use libfuzzer_sys::fuzz_target;
use naoforce_transport::capabilities::CapabilityMap;
use naoforce_transport::frame::{FrameDecoder, FrameError};
use naoforce_transport::meta::MetaObject;
use naoforce_transport::signature::Signature;
use naoforce_transport::value::{self, CodecOptions};

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, rest)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk % 32) + 1;
    let mut dec = FrameDecoder::new(1 << 16);
    let opts = CodecOptions::default();
    'outer: for part in rest.chunks(chunk) {
        dec.extend(part);
        loop {
            match dec.decode_next() {
                Ok(Some(msg)) => {
                    assert_eq!(msg.payload.len(), msg.header.size as usize);
                    let _ = value::decode(&Signature::Dynamic, &msg.payload, &opts);
                    let _ = CapabilityMap::decode(&msg.payload);
                    let _ = MetaObject::decode(&msg.payload, &opts);
                    // A re-encoded message decodes to the same message.
                    let bytes = msg.to_bytes().expect("encode");
                    let mut d2 = FrameDecoder::new(1 << 16);
                    d2.extend(&bytes);
                    assert_eq!(d2.decode_next().expect("re-decode"), Some(msg));
                }
                Ok(None) => break,
                Err(FrameError::UnsupportedVersion { .. }) => {}
                Err(_) => break 'outer,
            }
        }
    }
});
