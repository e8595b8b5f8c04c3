#![no_main]
//! Any bytes as a BLF file: records and rejects or an error, never a panic; a reject for every
//! damaged object, so the record ordinals count up without gaps.
use guidance_ingest::blf::for_each_record;
use guidance_ingest::record::Record;
use guidance_ingest::BusNames;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut buses = BusNames::default();
    let mut last = 0u64;
    let _ = for_each_record(data, &mut buses, |rec, _| {
        let n = match rec {
            Record::Frame(f) => f.line,
            Record::Reject(r) => r.line,
            Record::Meta => last + 1,
        };
        assert_eq!(n, last + 1, "record ordinals count up by one");
        last = n;
        Ok::<(), ()>(())
    });
});
