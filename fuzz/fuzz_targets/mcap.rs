#![no_main]
//! Any bytes as an MCAP file and any bytes as a CDR can_msgs/Frame: errors, never a panic.
use guidance_ingest::mcap_ros2::{decode_frame, for_each_message, McapItem};
use guidance_ingest::BusNames;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut buses = BusNames::default();
    let _ = decode_frame(data, 0, 1, &mut buses);
    let _ = for_each_message(data, |item| {
        if let McapItem::Frame { cdr, t_ns, ordinal } = item {
            let _ = decode_frame(cdr, t_ns, ordinal, &mut buses);
        }
    });
});
