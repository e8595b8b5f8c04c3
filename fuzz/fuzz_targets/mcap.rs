#![no_main]
//! Any bytes as an MCAP file and any bytes as a CDR can_msgs/Frame: errors, never a panic.
use guidance_ingest::mcap_ros2::{decode_frame, for_each_message_guarded, McapItem};
use guidance_ingest::BusNames;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut buses = BusNames::default();
    let _ = decode_frame(data, 0, 1, &mut buses);
    // The mcap crate panics on some corrupt chunks (ingest catches it: for_each_message_guarded);
    // libFuzzer's panic hook would abort before the catch, so it is silenced around that call
    // only, and our own decoding runs outside it.
    let mut cdrs = Vec::new();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let _ = for_each_message_guarded(data, |item| {
        if let McapItem::Frame {
            cdr,
            log_time_ns,
            ordinal,
        } = item
        {
            cdrs.push((cdr.to_vec(), log_time_ns, ordinal));
        }
    });
    std::panic::set_hook(hook);
    for (cdr, log_time_ns, ordinal) in cdrs {
        let _ = decode_frame(&cdr, log_time_ns, ordinal, &mut buses);
    }
});
