//! The method tables the server publishes: the actions every object answers, the
//! ServiceDirectory, NAOqi 2.8's ALMemory and the subscriber objects, as [`MetaObject`]s.
//!
//! Uids, names and signatures are those of libqi 4.0.3's ServiceDirectory and of a NAOqi 2.8
//! (NAO V6) ALMemory metaObject (see docs/protocol.md and the captures under
//! `crates/naoforce-transport/tests/data/`); a client looks methods up by name, so the ids only
//! have to be consistent, but keeping the real ones makes tools that hard-code them work.

use crate::meta::{META_OBJECT_SIGNATURE, MetaMethod, MetaObject, MetaSignal};

/// Which ServiceInfo struct the ServiceDirectory publishes and returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ServiceInfoForm {
    /// libqi 4: `(sIsI[s]ss)`, 7 fields with the 20-byte objectUid (the default: a libqi
    /// 4.0.3 client refuses the 6-field form with "Unable to convert call result to target
    /// type: from (String,UInt32,String,UInt32,List<String>,String) to ServiceInfo").
    #[default]
    Libqi4,
    /// NAOqi 2.8 (NAO V6): `(sIsI[s]s)`, 6 fields, no objectUid, for clients of that era.
    Naoqi28,
}

impl ServiceInfoForm {
    /// The ServiceInfo signature string.
    pub fn signature(self) -> &'static str {
        match self {
            Self::Naoqi28 => {
                "(sIsI[s]s)<ServiceInfo,name,serviceId,machineId,processId,endpoints,sessionId>"
            }
            Self::Libqi4 => {
                "(sIsI[s]ss)<ServiceInfo,name,serviceId,machineId,processId,endpoints,sessionId,objectUid>"
            }
        }
    }
}

/// Uids of the actions every object answers (libqi's "bound object" members).
pub mod action {
    /// `registerEvent::(IIL) -> L`.
    pub const REGISTER_EVENT: u32 = 0;
    /// `unregisterEvent::(IIL) -> v`.
    pub const UNREGISTER_EVENT: u32 = 1;
    /// `metaObject::(I) -> MetaObject`.
    pub const META_OBJECT: u32 = 2;
    /// `terminate::(I) -> v`.
    pub const TERMINATE: u32 = 3;
    /// `property::(m) -> m`.
    pub const PROPERTY: u32 = 5;
    /// `setProperty::(mm) -> v`.
    pub const SET_PROPERTY: u32 = 6;
    /// `properties::() -> [s]`.
    pub const PROPERTIES: u32 = 7;
    /// `registerEventWithSignature::(IILs) -> L`.
    pub const REGISTER_EVENT_WITH_SIGNATURE: u32 = 8;
    /// `isStatsEnabled::() -> b`.
    pub const IS_STATS_ENABLED: u32 = 80;
    /// `enableStats::(b) -> v`.
    pub const ENABLE_STATS: u32 = 81;
    /// `stats::() -> {I MethodStatistics}`.
    pub const STATS: u32 = 82;
    /// `clearStats::() -> v`.
    pub const CLEAR_STATS: u32 = 83;
    /// `isTraceEnabled::() -> b`.
    pub const IS_TRACE_ENABLED: u32 = 84;
    /// `enableTrace::(b) -> v`.
    pub const ENABLE_TRACE: u32 = 85;
    /// Signal `traceObject`.
    pub const TRACE_OBJECT: u32 = 86;
}

/// ServiceDirectory member uids.
pub mod sd {
    /// `service::(s) -> ServiceInfo`.
    pub const SERVICE: u32 = 100;
    /// `services::() -> [ServiceInfo]`.
    pub const SERVICES: u32 = 101;
    /// `registerService::(ServiceInfo) -> I`.
    pub const REGISTER_SERVICE: u32 = 102;
    /// `unregisterService::(I) -> v`.
    pub const UNREGISTER_SERVICE: u32 = 103;
    /// `serviceReady::(I) -> v`.
    pub const SERVICE_READY: u32 = 104;
    /// `updateServiceInfo::(ServiceInfo) -> v`.
    pub const UPDATE_SERVICE_INFO: u32 = 105;
    /// Signal `serviceAdded::(Is)`.
    pub const SERVICE_ADDED: u32 = 106;
    /// Signal `serviceRemoved::(Is)`.
    pub const SERVICE_REMOVED: u32 = 107;
    /// `machineId::() -> s`.
    pub const MACHINE_ID: u32 = 108;
    /// `_socketOfService::(I) -> o`.
    pub const SOCKET_OF_SERVICE: u32 = 109;
}

/// The subscriber object's signal `signal::(m)`.
pub const SUBSCRIBER_SIGNAL: u32 = 100;

const STATS_SIGNATURE: &str = "{I(I(fff)<MinMaxSum,minValue,maxValue,cumulatedValue>(fff)<MinMaxSum,minValue,maxValue,cumulatedValue>(fff)<MinMaxSum,minValue,maxValue,cumulatedValue>)<MethodStatistics,count,wall,user,system>}";
const TRACE_SIGNATURE: &str = "((IiIm(ll)<timeval,tv_sec,tv_usec>llII)<EventTrace,id,kind,slotId,arguments,timestamp,userUsTime,systemUsTime,callerContext,calleeContext>)";

fn method(uid: u32, name: &str, params: &str, ret: &str, description: &str) -> MetaMethod {
    MetaMethod {
        uid,
        return_signature: ret.to_string(),
        name: name.to_string(),
        parameters_signature: params.to_string(),
        description: description.to_string(),
        parameters: Vec::new(),
        return_description: String::new(),
    }
}

fn signal(uid: u32, name: &str, signature: &str) -> MetaSignal {
    MetaSignal {
        uid,
        name: name.to_string(),
        signature: signature.to_string(),
    }
}

/// The members every object has (uids 0–8 and 80–86), in uid order.
fn base_methods() -> Vec<MetaMethod> {
    use action::*;
    vec![
        method(REGISTER_EVENT, "registerEvent", "(IIL)", "L", ""),
        method(UNREGISTER_EVENT, "unregisterEvent", "(IIL)", "v", ""),
        method(META_OBJECT, "metaObject", "(I)", META_OBJECT_SIGNATURE, ""),
        method(TERMINATE, "terminate", "(I)", "v", ""),
        method(PROPERTY, "property", "(m)", "m", ""),
        method(SET_PROPERTY, "setProperty", "(mm)", "v", ""),
        method(PROPERTIES, "properties", "()", "[s]", ""),
        method(
            REGISTER_EVENT_WITH_SIGNATURE,
            "registerEventWithSignature",
            "(IILs)",
            "L",
            "",
        ),
        method(IS_STATS_ENABLED, "isStatsEnabled", "()", "b", ""),
        method(ENABLE_STATS, "enableStats", "(b)", "v", ""),
        method(STATS, "stats", "()", STATS_SIGNATURE, ""),
        method(CLEAR_STATS, "clearStats", "()", "v", ""),
        method(IS_TRACE_ENABLED, "isTraceEnabled", "()", "b", ""),
        method(ENABLE_TRACE, "enableTrace", "(b)", "v", ""),
    ]
}

fn trace_signal() -> MetaSignal {
    signal(action::TRACE_OBJECT, "traceObject", TRACE_SIGNATURE)
}

/// The ServiceDirectory's metaObject (22 methods, 3 signals, as libqi 4.0.3 publishes it).
pub fn service_directory(form: ServiceInfoForm) -> MetaObject {
    use sd::*;
    let si = form.signature();
    let mut methods = base_methods();
    methods.extend([
        method(SERVICE, "service", "(s)", si, ""),
        method(SERVICES, "services", "()", &format!("[{si}]"), ""),
        method(
            REGISTER_SERVICE,
            "registerService",
            &format!("({si})"),
            "I",
            "",
        ),
        method(UNREGISTER_SERVICE, "unregisterService", "(I)", "v", ""),
        method(SERVICE_READY, "serviceReady", "(I)", "v", ""),
        method(
            UPDATE_SERVICE_INFO,
            "updateServiceInfo",
            &format!("({si})"),
            "v",
            "",
        ),
        method(MACHINE_ID, "machineId", "()", "s", ""),
        method(SOCKET_OF_SERVICE, "_socketOfService", "(I)", "o", ""),
    ]);
    MetaObject {
        methods,
        signals: vec![
            trace_signal(),
            signal(SERVICE_ADDED, "serviceAdded", "(Is)"),
            signal(SERVICE_REMOVED, "serviceRemoved", "(Is)"),
        ],
        properties: Vec::new(),
        description: String::new(),
    }
}

/// ALMemory members of NAOqi 2.8 (NAO V6): `(uid, name, parameters, return)`.
pub const ALMEMORY_METHODS: &[(u32, &str, &str, &str)] = &[
    // ALModule part
    (100, "exit", "()", "v"),
    (101, "__pCall", "(I[m])", "i"),
    (102, "pCall", "(m)", "m"),
    (103, "version", "()", "s"),
    (104, "ping", "()", "b"),
    (105, "getMethodList", "()", "[s]"),
    (106, "getMethodHelp", "(s)", "m"),
    (107, "getModuleHelp", "()", "m"),
    (108, "wait", "(ii)", "b"),
    (109, "wait", "(i)", "v"),
    (110, "isRunning", "(i)", "b"),
    (111, "stop", "(i)", "v"),
    (112, "getBrokerName", "()", "s"),
    (113, "getUsage", "(s)", "s"),
    // ALMemory part
    (114, "declareEvent", "(s)", "v"),
    (115, "declareEvent", "(ss)", "v"),
    (116, "getData", "(s)", "m"),
    (117, "getData", "(si)", "m"),
    (118, "subscriber", "(s)", "o"),
    (119, "getTimestamp", "(s)", "m"),
    (120, "getEventHistory", "(s)", "m"),
    (121, "getDataList", "(s)", "[s]"),
    (122, "getDataListName", "()", "[s]"),
    (123, "getDataOnChange", "(si)", "m"),
    (124, "getDataPtr", "(s)", "X"),
    (125, "getIntPtr", "(s)", "X"),
    (126, "getFloatPtr", "(s)", "X"),
    (127, "getEventList", "()", "[s]"),
    (128, "getExtractorEvent", "(s)", "[s]"),
    (129, "getListData", "(m)", "m"),
    (130, "getMicroEventList", "()", "[s]"),
    (131, "getSubscribers", "(s)", "[s]"),
    (132, "getType", "(s)", "s"),
    (133, "insertData", "(si)", "v"),
    (134, "insertData", "(sf)", "v"),
    (135, "insertData", "(ss)", "v"),
    (136, "insertData", "(sm)", "v"),
    (137, "insertListData", "(m)", "v"),
    (138, "raiseEvent", "(sm)", "v"),
    (139, "raiseMicroEvent", "(sm)", "v"),
    (140, "removeData", "(s)", "v"),
    (141, "removeEvent", "(s)", "v"),
    (142, "removeMicroEvent", "(s)", "v"),
    (143, "subscribeToEvent", "(sss)", "v"),
    (144, "subscribeToEvent", "(ssss)", "v"),
    (145, "subscribeToMicroEvent", "(ssss)", "v"),
    (146, "unregisterModuleReference", "(s)", "v"),
    (147, "_perf", "()", "v"),
    (148, "unsubscribeToEvent", "(ss)", "v"),
    (149, "unsubscribeToMicroEvent", "(ss)", "v"),
    (150, "_insertObject", "(smi)", "v"),
    (151, "_subscribeOnDataSetTimePolicy", "(ssi)", "v"),
    (152, "_subscribeOnDataSetSynchronizeResponse", "(ssb)", "v"),
    (153, "setDescription", "(ss)", "v"),
    (154, "getDescriptionList", "([s])", "m"),
    (155, "addMapping", "(sss)", "v"),
    (156, "addMapping", "(s{ss})", "v"),
];

/// ALMemory's metaObject: the base members plus [`ALMEMORY_METHODS`] (71 methods, 1 signal).
pub fn almemory() -> MetaObject {
    let mut methods = base_methods();
    methods.extend(
        ALMEMORY_METHODS
            .iter()
            .map(|&(uid, name, params, ret)| method(uid, name, params, ret, "")),
    );
    MetaObject {
        methods,
        signals: vec![trace_signal()],
        properties: Vec::new(),
        description: String::new(),
    }
}

/// The metaObject of the objects `ALMemory.subscriber(key)` returns: the base members and the
/// signal `signal::(m)` (uid 100), emitted by raiseEvent/insertData of the key.
pub fn subscriber() -> MetaObject {
    MetaObject {
        methods: base_methods(),
        signals: vec![trace_signal(), signal(SUBSCRIBER_SIGNAL, "signal", "(m)")],
        properties: Vec::new(),
        description: String::new(),
    }
}

/// Parameters and return signature of a member, for dispatch.
pub fn lookup(meta: &MetaObject, uid: u32) -> Option<&MetaMethod> {
    meta.method_by_uid(uid)
}
