//! A relayed message keeps the header it came with: its sequence number (so that a receiver
//! counts what the whole path lost) and the stamp the relay gave it; the publisher's own
//! sequence then continues from it. What rtcd-bridge publishes with.

use rtcd_hal::bytes::{as_bytes, copy_from_bytes};
use rtcd_hal::device::Sink;
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{ConveyorSensors, Header};

#[test]
fn a_forwarded_message_keeps_its_header_and_the_sequence_continues_from_it() {
    let instance = format!("fwd{}", std::process::id());
    let node = IpcNode::open(&instance, "relay").unwrap();
    let mut tx = node
        .publisher::<ConveyorSensors>(Plant::Conveyor, Channel::Sensors)
        .unwrap();
    let mut rx = node
        .subscriber::<ConveyorSensors>(Plant::Conveyor, Channel::Sensors)
        .unwrap();
    let from_afar = ConveyorSensors {
        header: Header {
            seq: 41,
            stamp_ns: 7,
        },
        belt_counts: 1234,
        rel_e_m: -0.002,
        ..Default::default()
    };
    let relayed = Header {
        seq: 41,
        stamp_ns: 99,
    };
    let bytes = as_bytes(&from_afar).to_vec();
    assert_eq!(
        tx.forward_in_place(relayed, |v| copy_from_bytes(v, &bytes))
            .unwrap(),
        relayed
    );
    let got = rx.receive_one().unwrap().expect("the relayed message");
    assert_eq!(got.header, relayed);
    assert_eq!((got.belt_counts, got.rel_e_m), (1234, -0.002));
    let next = tx.send(ConveyorSensors::default()).unwrap();
    assert_eq!(next.seq, 42);
    assert_eq!(rx.receive_one().unwrap().unwrap().header.seq, 42);
    assert_eq!(rx.gap_counter().gaps, 0);
}
