//! The qi server against libqi's own bytes (captures of libqi 4.0.3) and hand-made messages:
//! handshake, metaObjects, ALMemory calls, events, errors and misbehaving clients.

mod server_util;

use naoforce_transport::frame::{Address, Flags, MessageType};
use naoforce_transport::meta::MetaObject;
use naoforce_transport::server::{MapBackend, ServerConfig, ServiceInfoForm};
use naoforce_transport::value::{CodecOptions, Value};
use server_util::*;
use std::sync::Arc;

const AUTH_REQ: &str = include_str!("server_data/cap01_auth_req.hex");
const AUTH_REPLY: &str = include_str!("server_data/cap01_auth_reply.hex");
const SD_META_REPLY: &str = include_str!("server_data/cap01_sd_meta_reply.hex");
const SUBSCRIBER_META: &str = include_str!("server_data/cap08_subscriber_meta.hex");

fn backend() -> Arc<MapBackend> {
    Arc::new(MapBackend::with([
        ("Device/A".to_string(), Value::Float(-1.5)),
        ("Device/B".to_string(), Value::Int32(7)),
        ("Device/S".to_string(), Value::string("nao")),
    ]))
}

async fn server() -> TestServer {
    TestServer::start(backend(), ServerConfig::default()).await
}

#[tokio::test]
async fn authenticate_reply_is_byte_identical_to_libqi() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    c.send_bytes(&hex(AUTH_REQ)).await;
    let m = c.recv().await.expect("auth reply");
    let mut got = Vec::new();
    naoforce_transport::frame::encode_message(&mut got, &m.header, &m.payload).unwrap();
    assert_eq!(got, hex(AUTH_REPLY));
}

#[tokio::test]
async fn service_directory_metaobject_is_byte_identical_to_libqi() {
    let srv = TestServer::start(
        backend(),
        ServerConfig {
            service_info: ServiceInfoForm::Libqi4,
            ..ServerConfig::default()
        },
    )
    .await;
    let mut c = RawClient::connect(srv.addr).await;
    c.send_bytes(&hex(AUTH_REQ)).await;
    c.recv().await.expect("auth reply");
    let m = c.call(Address::new(1, 1, 2), &0u32.to_le_bytes()).await;
    let expected = hex(SD_META_REPLY);
    assert_eq!(&m.payload[..], &expected[28..]);
}

#[tokio::test]
async fn almemory_and_subscriber_metaobjects_match_naoqi_28() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    c.authenticate().await;
    let m = c.call(Address::new(2, 1, 2), &0u32.to_le_bytes()).await;
    let mo = MetaObject::decode(&m.payload, &CodecOptions::default()).unwrap();
    assert_eq!(mo.methods.len(), 71);
    let gl = mo.method("getListData", "(m)").expect("getListData::(m)");
    assert_eq!((gl.uid, gl.return_signature.as_str()), (129, "m"));
    for (uid, params) in [(133, "(si)"), (134, "(sf)"), (135, "(ss)"), (136, "(sm)")] {
        assert_eq!(mo.method("insertData", params).map(|m| m.uid), Some(uid));
    }
    assert_eq!(mo.method("subscriber", "(s)").map(|m| m.uid), Some(118));
    assert_eq!(mo.method("getData", "(s)").map(|m| m.uid), Some(116));
    assert_eq!(mo.method("insertListData", "(m)").map(|m| m.uid), Some(137));
    assert_eq!(mo.method("raiseEvent", "(sm)").map(|m| m.uid), Some(138));

    // subscriber(key) -> o: the metaObject libqi's subscriber objects have.
    let body = enc("(s)", &Value::Tuple(vec![s("Test/Event")]));
    let m = c.call(Address::new(2, 1, 118), &body).await;
    assert_eq!(m.header.ty, MessageType::Reply);
    let meta = hex(SUBSCRIBER_META);
    assert_eq!(&m.payload[..meta.len()], &meta[..]);
    // then service 2, object id >= 2, 20-byte UID (ObjectPtrUID shared)
    assert_eq!(m.payload.len(), meta.len() + 8 + 20);
    let service = u32::from_le_bytes(m.payload[meta.len()..meta.len() + 4].try_into().unwrap());
    let object = u32::from_le_bytes(
        m.payload[meta.len() + 4..meta.len() + 8]
            .try_into()
            .unwrap(),
    );
    assert_eq!(service, 2);
    assert!(object >= 2);
}

#[tokio::test]
async fn libqi_connect_sequence_and_service_lookup() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    c.authenticate().await;
    // registerEvent on serviceAdded / serviceRemoved, as libqi does on connect
    for (signal, link) in [(106u32, 455266533389u64), (107, 459561500686)] {
        let body = enc(
            "(IIL)",
            &Value::Tuple(vec![
                Value::UInt32(1),
                Value::UInt32(signal),
                Value::UInt64(link),
            ]),
        );
        let m = c.call(Address::new(1, 1, 0), &body).await;
        assert_eq!(m.header.ty, MessageType::Reply);
        assert_eq!(m.payload.len(), 8);
    }
    let m = c.call(Address::new(1, 1, 108), &[]).await;
    let machine_id = dec("s", &m.payload);
    assert_eq!(machine_id.as_str(), Some(srv.server.machine_id()));
    let body = enc("(s)", &Value::Tuple(vec![s("ALMemory")]));
    let m = c.call(Address::new(1, 1, 100), &body).await;
    let info = dec("(sIsI[s]ss)", &m.payload);
    let fields = info.as_list().unwrap();
    assert_eq!(fields[0].as_str(), Some("ALMemory"));
    assert_eq!(fields[1], Value::UInt32(2));
    assert_eq!(fields[2].as_str(), Some(srv.server.machine_id()));
    let endpoints: Vec<&str> = fields[4]
        .as_list()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    assert_eq!(
        endpoints,
        vec!["qi:ServiceDirectory", "qi:ALMemory", srv.url().as_str()]
    );
    // unknown service
    let body = enc("(s)", &Value::Tuple(vec![s("NoSuchService")]));
    let m = c.call(Address::new(1, 1, 100), &body).await;
    assert_eq!(
        error_text(&m),
        "Cannot find service 'NoSuchService' in index"
    );
}

#[tokio::test]
async fn almemory_calls() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    c.authenticate().await;
    let v = c
        .get_list_data(&["Device/A", "Device/B", "No/Such", "Device/S"])
        .await;
    assert_eq!(v[0].as_f64(), Some(-1.5));
    assert!(
        matches!(v[0].unwrapped(), Value::Float(_)),
        "float sensor value: {:?}",
        v[0]
    );
    assert_eq!(v[1].as_i64(), Some(7));
    assert!(v[2].is_void());
    assert_eq!(v[3].as_str(), Some("nao"));

    // the fast path (plain call, m<[m]> or m<[s]>) and the general path (DynamicPayload)
    // answer the same bytes
    let keys = ["Device/A", "Device/B", "No/Such", "Device/S"];
    let as_m = Value::dynamic(Value::List(
        keys.iter().map(|k| Value::dynamic(s(k))).collect(),
    ));
    let plain = c
        .call(
            Address::new(2, 1, 129),
            &enc("(m)", &Value::Tuple(vec![as_m.clone()])),
        )
        .await;
    let body = enc("m", &Value::dynamic(Value::Tuple(vec![as_m])));
    let id = c
        .send(
            MessageType::Call,
            Address::new(2, 1, 129),
            Flags::DYNAMIC_PAYLOAD,
            &body,
        )
        .await;
    let general = c.answer(id).await;
    assert_eq!(plain.header.ty, MessageType::Reply);
    assert_eq!(plain.payload, general.payload);

    // getData: present and missing
    let body = enc("(s)", &Value::Tuple(vec![s("Device/A")]));
    let m = c.call(Address::new(2, 1, 116), &body).await;
    assert_eq!(dec("m", &m.payload).as_f64(), Some(-1.5));
    let body = enc("(s)", &Value::Tuple(vec![s("No/Such")]));
    let m = c.call(Address::new(2, 1, 116), &body).await;
    assert_eq!(error_text(&m), "ALMemory::getData: key not found: No/Such");

    // insertData overloads and insertListData, read back
    let ins = |sig: &str, k: &str, v: Value| enc(sig, &Value::Tuple(vec![s(k), v]));
    for (uid, sigs, key, v) in [
        (133u32, "(si)", "Mine/I", Value::Int32(42)),
        (134, "(sf)", "Mine/F", Value::Float(1.5)),
        (135, "(ss)", "Mine/S", s("hello")),
        (136, "(sm)", "Mine/M", Value::dynamic(Value::Double(0.25))),
    ] {
        let m = c.call(Address::new(2, 1, uid), &ins(sigs, key, v)).await;
        assert_eq!(m.header.ty, MessageType::Reply, "{sigs}");
        assert!(m.payload.is_empty());
    }
    let pairs = Value::dynamic(Value::List(vec![
        Value::dynamic(Value::List(vec![
            Value::dynamic(s("Mine/A")),
            Value::dynamic(Value::Double(0.5)),
        ])),
        Value::dynamic(Value::List(vec![
            Value::dynamic(s("Mine/B")),
            Value::dynamic(s("text")),
        ])),
    ]));
    let m = c
        .call(
            Address::new(2, 1, 137),
            &enc("(m)", &Value::Tuple(vec![pairs])),
        )
        .await;
    assert_eq!(m.header.ty, MessageType::Reply);
    let v = c
        .get_list_data(&["Mine/I", "Mine/F", "Mine/S", "Mine/M", "Mine/A", "Mine/B"])
        .await;
    assert_eq!(v[0].as_i64(), Some(42));
    assert_eq!(v[1].as_f64(), Some(1.5));
    assert_eq!(v[2].as_str(), Some("hello"));
    assert_eq!(v[3].as_f64(), Some(0.25));
    assert_eq!(v[4].as_f64(), Some(0.5));
    assert_eq!(v[5].as_str(), Some("text"));

    // getDataListName, getType
    let m = c.call(Address::new(2, 1, 122), &[]).await;
    let names = dec("[s]", &m.payload);
    let names: Vec<&str> = names
        .as_list()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    assert!(
        names.contains(&"Mine/A") && names.contains(&"Device/A"),
        "{names:?}"
    );
    let m = c
        .call(
            Address::new(2, 1, 132),
            &enc("(s)", &Value::Tuple(vec![s("Mine/S")])),
        )
        .await;
    assert_eq!(dec("s", &m.payload).as_str(), Some("String"));

    // a DynamicPayload call (what libqi sends when it cannot convert an argument)
    let body = enc(
        "m",
        &Value::dynamic(Value::Tuple(vec![Value::dynamic(s("Device/A"))])),
    );
    let id = c
        .send(
            MessageType::Call,
            Address::new(2, 1, 116),
            Flags::DYNAMIC_PAYLOAD,
            &body,
        )
        .await;
    let m = c.answer(id).await;
    assert_eq!(dec("m", &m.payload).as_f64(), Some(-1.5));
    let body = enc(
        "m",
        &Value::dynamic(Value::Tuple(vec![Value::dynamic(Value::Int64(42))])),
    );
    let id = c
        .send(
            MessageType::Call,
            Address::new(2, 1, 116),
            Flags::DYNAMIC_PAYLOAD,
            &body,
        )
        .await;
    let m = c.answer(id).await;
    assert!(error_text(&m).contains("expected a string"));
}

#[tokio::test]
async fn errors_keep_the_connection_up() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    c.authenticate().await;
    // unknown action: libqi's text with address and id
    let id = c
        .send(MessageType::Call, Address::new(2, 1, 999), Flags::NONE, &[])
        .await;
    let m = c.answer(id).await;
    assert_eq!(
        error_text(&m),
        format!("No such method {{2.1.999, id:{id}}}")
    );
    // body too short for (s)
    let m = c.call(Address::new(2, 1, 116), &[42, 0, 0, 0]).await;
    assert_eq!(error_text(&m), "ISerialization error Status Read Past End");
    // wrong argument kind for getListData
    let m = c
        .call(
            Address::new(2, 1, 129),
            &enc("(m)", &Value::Tuple(vec![Value::dynamic(Value::Int32(3))])),
        )
        .await;
    assert!(error_text(&m).contains("expected a list of keys"));
    // unknown object
    let m = c.call(Address::new(7, 1, 2), &0u32.to_le_bytes()).await;
    assert!(error_text(&m).starts_with("No such object"));
    // header version 1: Error, connection kept (libqi's behaviour)
    let mut raw = Vec::new();
    let h = naoforce_transport::frame::Header {
        version: 1,
        ..naoforce_transport::frame::Header::new(77, MessageType::Call, Address::new(1, 1, 108))
    };
    naoforce_transport::frame::encode_message(&mut raw, &h, &[]).unwrap();
    c.send_bytes(&raw).await;
    let m = c.answer(77).await;
    assert_eq!(
        error_text(&m),
        "Cannot negotiate QiMessaging connection: remote end doesn't support binary protocol v1"
    );
    // still serving
    let v = c.get_list_data(&["Device/A"]).await;
    assert_eq!(v[0].as_f64(), Some(-1.5));
}

#[tokio::test]
async fn no_authenticate_gets_capabilities_then_service() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    // an old client calling the SD directly
    let v = c.get_list_data(&["Device/B"]).await;
    assert_eq!(v[0].as_i64(), Some(7));
    let cap = c.stash.first().expect("a Capability message first");
    assert_eq!(cap.header.ty, MessageType::Capability);
    let caps = dec("{sm}", &cap.payload);
    assert!(matches!(caps, Value::Map(ref e) if e.len() == 6));
}

#[tokio::test]
async fn subscriber_events_on_raise_insert_and_post() {
    let srv = server().await;
    let mut a = RawClient::connect(srv.addr).await;
    let mut b = RawClient::connect(srv.addr).await;
    a.authenticate().await;
    b.authenticate().await;
    let body = enc("(s)", &Value::Tuple(vec![s("Test/Event")]));
    let m = a.call(Address::new(2, 1, 118), &body).await;
    let obj = u32::from_le_bytes(
        m.payload[m.payload.len() - 24..m.payload.len() - 20]
            .try_into()
            .unwrap(),
    );
    let link = (100u64 << 32) | 20;
    let reg = enc(
        "(IIL)",
        &Value::Tuple(vec![
            Value::UInt32(2),
            Value::UInt32(100),
            Value::UInt64(link),
        ]),
    );
    let m = a.call(Address::new(2, obj, 0), &reg).await;
    assert_eq!(m.header.ty, MessageType::Reply);
    // b raises the event; a receives it
    let raise = enc(
        "(sm)",
        &Value::Tuple(vec![s("Test/Event"), Value::dynamic(Value::Double(1.25))]),
    );
    let m = b.call(Address::new(2, 1, 138), &raise).await;
    assert_eq!(m.header.ty, MessageType::Reply);
    let ev = a.recv().await.expect("event");
    assert_eq!(ev.header.ty, MessageType::Event);
    assert_eq!(ev.header.address, Address::new(2, obj, 100));
    assert_eq!(
        dec("(m)", &ev.payload).as_list().unwrap()[0].as_f64(),
        Some(1.25)
    );
    // insertData of the key fires too
    let ins = enc("(ss)", &Value::Tuple(vec![s("Test/Event"), s("second")]));
    b.call(Address::new(2, 1, 135), &ins).await;
    let ev = a.recv().await.expect("event");
    assert_eq!(
        dec("(m)", &ev.payload).as_list().unwrap()[0].as_str(),
        Some("second")
    );
    // a Post to the signal emits it (the poster is subscribed, so it gets it back)
    let post = enc("(m)", &Value::Tuple(vec![Value::dynamic(s("posted"))]));
    a.send(
        MessageType::Post,
        Address::new(2, obj, 100),
        Flags::NONE,
        &post,
    )
    .await;
    let ev = a.recv().await.expect("event");
    assert_eq!(
        dec("(m)", &ev.payload).as_list().unwrap()[0].as_str(),
        Some("posted")
    );
    // unregister: no more events
    let m = a.call(Address::new(2, obj, 1), &reg).await;
    assert_eq!(m.header.ty, MessageType::Reply);
    b.call(Address::new(2, 1, 138), &raise).await;
    let m = a.call(Address::new(1, 1, 108), &[]).await;
    assert_eq!(m.header.ty, MessageType::Reply);
    assert!(
        a.stash.iter().all(|m| m.header.ty != MessageType::Event),
        "{:?}",
        a.stash
    );
}

#[tokio::test]
async fn misbehaving_clients_are_dropped_alone() {
    let srv = TestServer::start(
        backend(),
        ServerConfig {
            max_body: 64 * 1024,
            ..ServerConfig::default()
        },
    )
    .await;
    let mut good = RawClient::connect(srv.addr).await;
    good.authenticate().await;

    // bad magic (the byte-swapped magic of capture 13)
    let mut bad = RawClient::connect(srv.addr).await;
    bad.authenticate().await;
    bad.send_bytes(&hex(
        "42addE42 0300000000000000 0000 04 00 01000000 01000000 6c000000",
    ))
    .await;
    assert!(
        bad.closed_by_server().await,
        "bad magic must close the connection"
    );

    // garbage from the first byte
    let mut garbage = RawClient::connect(srv.addr).await;
    garbage
        .send_bytes(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
        .await;
    assert!(garbage.closed_by_server().await);

    // oversized body
    let mut big = RawClient::connect(srv.addr).await;
    big.authenticate().await;
    let mut h = hex("42dead42 05000000 00000200 0000 01 00 02000000 01000000 81000000");
    h.extend_from_slice(&[0u8; 16]);
    big.send_bytes(&h).await;
    assert!(
        big.closed_by_server().await,
        "oversized body must close the connection"
    );

    // disconnect mid-message
    let mut cut = RawClient::connect(srv.addr).await;
    cut.authenticate().await;
    cut.send_bytes(&hex(
        "42dead42 05000000 40000000 0000 01 00 02000000 01000000",
    ))
    .await;
    drop(cut);

    // the good client never noticed
    for _ in 0..10 {
        let v = good.get_list_data(&["Device/A"]).await;
        assert_eq!(v[0].as_f64(), Some(-1.5));
    }
    let stats = srv.server.stats();
    let deadline = std::time::Instant::now() + WAIT;
    while stats.dropped.load(std::sync::atomic::Ordering::Relaxed) < 4
        && std::time::Instant::now() < deadline
    {
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    assert!(stats.dropped.load(std::sync::atomic::Ordering::Relaxed) >= 4);
}

#[tokio::test]
async fn split_messages_and_coalesced_messages() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    // the authenticate request one byte at a time
    for b in hex(AUTH_REQ) {
        c.send_bytes(&[b]).await;
    }
    let m = c.recv().await.expect("auth reply");
    assert_eq!(m.header.ty, MessageType::Reply);
    // three calls in one write
    let mut raw = Vec::new();
    for id in [10u32, 11, 12] {
        let h =
            naoforce_transport::frame::Header::new(id, MessageType::Call, Address::new(1, 1, 108));
        naoforce_transport::frame::encode_message(&mut raw, &h, &[]).unwrap();
    }
    c.send_bytes(&raw).await;
    for id in [10u32, 11, 12] {
        let m = c.answer(id).await;
        assert_eq!(m.header.ty, MessageType::Reply);
    }
}

#[tokio::test]
async fn optional_whole_call_error_for_a_missing_key_in_get_list_data() {
    let srv = TestServer::start(
        backend(),
        ServerConfig {
            missing_key_error_in_list: true,
            ..ServerConfig::default()
        },
    )
    .await;
    let mut c = RawClient::connect(srv.addr).await;
    c.authenticate().await;
    let v = c.get_list_data(&["Device/A", "Device/B"]).await;
    assert_eq!(v.len(), 2);
    for items in [
        Value::List(vec![s("Device/A"), s("No/Such")]),
        Value::List(vec![
            Value::dynamic(s("Device/A")),
            Value::dynamic(s("No/Such")),
        ]),
    ] {
        let body = enc("(m)", &Value::Tuple(vec![Value::dynamic(items)]));
        let m = c.call(Address::new(2, 1, 129), &body).await;
        assert_eq!(
            error_text(&m),
            "ALMemory::getListData: key not found: No/Such"
        );
    }
}

#[tokio::test]
async fn empty_capabilities_mean_absolute_endpoints_and_no_object_uid() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    // authenticate with {} (capture 12): full answer, state Done
    let m = c.call(Address::new(0, 0, 8), &[0, 0, 0, 0]).await;
    let caps = dec("{sm}", &m.payload);
    let Value::Map(entries) = caps else {
        panic!("a map")
    };
    let state = entries
        .iter()
        .find(|(k, _)| k.as_str() == Some("__qi_auth_state"))
        .map(|(_, v)| v.as_i64());
    assert_eq!(state, Some(Some(3)));
    let body = enc("(s)", &Value::Tuple(vec![s("ALMemory")]));
    let m = c.call(Address::new(1, 1, 100), &body).await;
    let info = dec("(sIsI[s]ss)", &m.payload);
    let endpoints: Vec<&str> = info.as_list().unwrap()[4]
        .as_list()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    assert_eq!(endpoints, vec![srv.url().as_str()]);
    let body = enc("(s)", &Value::Tuple(vec![s("Raw/Event2")]));
    let m = c.call(Address::new(2, 1, 118), &body).await;
    assert_eq!(
        m.payload.len(),
        hex(SUBSCRIBER_META).len() + 8,
        "no 20-byte UID"
    );
    // terminate is a Post (no answer), Cancel is ignored, the connection goes on
    c.send(
        MessageType::Post,
        Address::new(2, 2, 3),
        Flags::NONE,
        &2u32.to_le_bytes(),
    )
    .await;
    c.send(
        MessageType::Cancel,
        Address::new(2, 1, 0),
        Flags::NONE,
        &5u32.to_le_bytes(),
    )
    .await;
    let m = c.call(Address::new(1, 1, 108), &[]).await;
    assert_eq!(m.header.ty, MessageType::Reply);
    assert!(c.stash.is_empty(), "unexpected messages: {:?}", c.stash);
}

#[tokio::test]
async fn naoqi_28_service_info_form() {
    let srv = TestServer::start(
        backend(),
        ServerConfig {
            service_info: ServiceInfoForm::Naoqi28,
            ..ServerConfig::default()
        },
    )
    .await;
    let mut c = RawClient::connect(srv.addr).await;
    c.authenticate().await;
    let m = c.call(Address::new(1, 1, 2), &0u32.to_le_bytes()).await;
    let mo = MetaObject::decode(&m.payload, &CodecOptions::default()).unwrap();
    let service = mo.method("service", "(s)").expect("service::(s)");
    assert_eq!(
        service.return_signature,
        "(sIsI[s]s)<ServiceInfo,name,serviceId,machineId,processId,endpoints,sessionId>"
    );
    let m = c.call(Address::new(1, 1, 101), &[]).await;
    let infos = dec("[(sIsI[s]s)]", &m.payload);
    let names: Vec<&str> = infos
        .as_list()
        .unwrap()
        .iter()
        .map(|i| i.as_list().unwrap()[0].as_str().unwrap())
        .collect();
    assert_eq!(names, vec!["ServiceDirectory", "ALMemory"]);
}

#[tokio::test]
async fn register_event_with_signature_gets_dynamic_payload_events() {
    let srv = server().await;
    let mut c = RawClient::connect(srv.addr).await;
    c.authenticate().await;
    let body = enc("(s)", &Value::Tuple(vec![s("Test/Dyn")]));
    let m = c.call(Address::new(2, 1, 118), &body).await;
    let obj = u32::from_le_bytes(
        m.payload[m.payload.len() - 24..m.payload.len() - 20]
            .try_into()
            .unwrap(),
    );
    let reg = enc(
        "(IILs)",
        &Value::Tuple(vec![
            Value::UInt32(2),
            Value::UInt32(100),
            Value::UInt64(7),
            s("(m)"),
        ]),
    );
    let m = c.call(Address::new(2, obj, 8), &reg).await;
    assert_eq!(m.header.ty, MessageType::Reply);
    let raise = enc(
        "(sm)",
        &Value::Tuple(vec![s("Test/Dyn"), Value::dynamic(Value::Int32(5))]),
    );
    c.call(Address::new(2, 1, 138), &raise).await;
    let ev = match c.stash.iter().find(|m| m.header.ty == MessageType::Event) {
        Some(ev) => ev.clone(),
        None => c.recv().await.expect("event"),
    };
    assert_eq!(ev.header.ty, MessageType::Event);
    assert!(ev.header.flags.contains(Flags::DYNAMIC_PAYLOAD));
    let v = dec("m", &ev.payload);
    assert_eq!(v.as_list().unwrap()[0].as_i64(), Some(5), "{v:?}");
}
