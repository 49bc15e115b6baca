//! A process on another host that publishes actuator commands straight onto a Zenoh key, as a
//! bridge would relay them (type name, size and attachment right): what the access test uses to
//! show that a key the bridge's configuration does not route into this host reaches nothing.
//!
//! `zenoh_put <endpoint> <key> <count>` prints `matching: <bool>` (whether any subscriber on the
//! key was reachable) and `put: <n>`.

use std::time::{Duration, Instant};

use rtcd_hal::bytes::as_bytes;
use rtcd_hal::wire::{command_mode, ActuatorCommand, Header};
use zenoh::bytes::Encoding;
use zenoh::Wait;

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, endpoint, key, count] = &args[..] else {
        return Err("usage: zenoh_put <endpoint> <key> <count>".into());
    };
    let count: u64 = count.parse()?;
    let session = rtcd_bridge::session::open(&[], std::slice::from_ref(endpoint))?;
    let type_name = rtcd_hal::wire::type_name::<ActuatorCommand>();
    let publisher = session
        .declare_publisher(key.clone())
        .encoding(Encoding::APPLICATION_OCTET_STREAM.with_schema(type_name))
        .wait()?;
    // Give the session time to learn the other side's subscriptions.
    let t = Instant::now();
    let mut matching = false;
    while t.elapsed() < Duration::from_secs(3) && !matching {
        matching = publisher.matching_status().wait()?.matching();
        std::thread::sleep(Duration::from_millis(50));
    }
    println!("matching: {matching}");
    let mut c = ActuatorCommand {
        mode: command_mode::DRIVE,
        n_channels: 1,
        ..Default::default()
    };
    c.values[0] = 99.0;
    for seq in 1..=count {
        c.header = Header {
            seq,
            stamp_ns: rtcd_hal::clock::monotonic_ns(),
        };
        publisher
            .put(as_bytes(&c))
            .attachment(rtcd_bridge::envelope::attachment(0))
            .wait()?;
        std::thread::sleep(Duration::from_millis(1));
    }
    println!("put: {count}");
    session.close().wait()?;
    Ok(())
}
