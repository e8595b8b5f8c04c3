#![no_main]
//! Any bytes as an MDF 4 file: records and rejects or an error, never a panic, and frames whose
//! payload fits their DLC.
use guidance_ingest::mf4::for_each_record;
use guidance_ingest::record::Record;
use guidance_ingest::BusNames;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut buses = BusNames::default();
    let _ = for_each_record(data, &mut buses, |rec, _| {
        if let Record::Frame(f) = rec {
            assert!(f.len as usize <= guidance_ingest::frame::MAX_DATA);
        }
        Ok::<(), ()>(())
    });
});
