//! Codec benchmarks: the per-call work of the daemon's polling loop.
//!
//! - decode of a getListData reply carrying 30 floats (`m<[m]>` of `m<f>`), with
//!   the ALMemory fast path and with the generic value decoder, and through the
//!   FrameDecoder from raw bytes;
//! - encode of the matching call (30 sensor keys as `m<[s]>`), from scratch and
//!   from a prepared key list.
//!
//! Run: `cargo bench -p naoforce-transport --bench codec`

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use naoforce_transport::almemory::{PreparedKeys, decode_list_reply};
use naoforce_transport::frame::{
    Address, FrameDecoder, Header, MessageType, begin_message, encode_message, finish_message,
};
use naoforce_transport::signature::Signature;
use naoforce_transport::value::{self, CodecOptions, Value};

fn keys() -> Vec<String> {
    (0..30)
        .map(|i| format!("Device/SubDeviceList/Joint{i:02}/Position/Sensor/Value"))
        .collect()
}

fn reply_body() -> Vec<u8> {
    let list = Value::List(
        (0..30)
            .map(|i| Value::dynamic(Value::Float(0.01 * i as f32)))
            .collect(),
    );
    let v = Value::dynamic_with(Signature::list(Signature::Dynamic), list);
    value::encode_to_vec(&Signature::Dynamic, &v, &CodecOptions::default()).unwrap()
}

fn bench(c: &mut Criterion) {
    let codec = CodecOptions::default();
    let body = reply_body();
    let mut framed = Vec::new();
    encode_message(
        &mut framed,
        &Header::new(42, MessageType::Reply, Address::new(2, 1, 129)),
        &body,
    )
    .unwrap();

    let mut out = Vec::with_capacity(30);
    c.bench_function(
        "getListData reply 30 floats: decode (ALMemory fast path)",
        |b| {
            b.iter(|| {
                out.clear();
                decode_list_reply(black_box(&body), &codec, &mut out).unwrap();
                black_box(&out);
            })
        },
    );
    c.bench_function("getListData reply 30 floats: decode (generic Value)", |b| {
        b.iter(|| value::decode(&Signature::Dynamic, black_box(&body), &codec).unwrap())
    });
    let mut dec = FrameDecoder::default();
    c.bench_function(
        "getListData reply 30 floats: frame + decode from bytes",
        |b| {
            b.iter(|| {
                dec.extend(black_box(&framed));
                let msg = dec.decode_next().unwrap().unwrap();
                out.clear();
                decode_list_reply(&msg.payload, &codec, &mut out).unwrap();
                black_box(&out);
            })
        },
    );

    let keys = keys();
    let prepared = PreparedKeys::new(&keys).unwrap();
    let header = Header::new(42, MessageType::Call, Address::new(2, 1, 129));
    let mut buf = Vec::with_capacity(4096);
    c.bench_function("getListData call 30 keys: encode from key strings", |b| {
        b.iter(|| {
            buf.clear();
            let p = PreparedKeys::new(black_box(&keys)).unwrap();
            let start = begin_message(&mut buf, &header);
            buf.extend_from_slice(p.body());
            finish_message(&mut buf, start).unwrap();
            black_box(&buf);
        })
    });
    c.bench_function("getListData call 30 keys: encode from prepared keys", |b| {
        b.iter(|| {
            buf.clear();
            let start = begin_message(&mut buf, &header);
            buf.extend_from_slice(black_box(prepared.body()));
            finish_message(&mut buf, start).unwrap();
            black_box(&buf);
        })
    });
    let list = Value::dynamic_with(
        Signature::list(Signature::String),
        Value::List(keys.iter().map(|k| Value::from(k.as_str())).collect()),
    );
    c.bench_function("getListData call 30 keys: encode via generic Value", |b| {
        b.iter(|| {
            buf.clear();
            let start = begin_message(&mut buf, &header);
            value::encode(&Signature::Dynamic, black_box(&list), &mut buf, &codec).unwrap();
            finish_message(&mut buf, start).unwrap();
            black_box(&buf);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
