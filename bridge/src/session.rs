//! The Zenoh session of a bridge or a measuring tool: peer mode, listening only on the endpoints
//! configured, connecting only to those configured, no multicast scouting and no gossip (so that
//! the bridge meets no Zenoh node it was not pointed at).

use zenoh::{Session, Wait};

use crate::error::BridgeError;

/// The Zenoh configuration for these endpoints.
pub fn zenoh_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, BridgeError> {
    let mut c = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let settings = [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
        // An endpoint this bridge cannot listen on is an error at start, not a silent bridge.
        // (A peer named in connect that is not up yet is retried in the background, Zenoh's
        // default for peers: the bridges of two hosts may start in either order.)
        ("listen/exit_on_failure", "true".to_string()),
    ];
    for (key, value) in settings {
        c.insert_json5(key, &value)
            .map_err(|e| BridgeError::zenoh("configure", key, e))?;
    }
    Ok(c)
}

/// Opens the session.
pub fn open(listen: &[String], connect: &[String]) -> Result<Session, BridgeError> {
    let config = zenoh_config(listen, connect)?;
    let on = if listen.is_empty() {
        connect.join(", ")
    } else {
        listen.join(", ")
    };
    zenoh::open(config)
        .wait()
        .map_err(|e| BridgeError::zenoh("open a session on", &on, e))
}
