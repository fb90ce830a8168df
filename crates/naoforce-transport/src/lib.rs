//! The qi messaging protocol (NAOqi, TCP 9559): a sans-IO codec, a tokio client and server,
//! typed ALMemory access, the recording format and the replay server.

pub mod recording;
pub mod server;
