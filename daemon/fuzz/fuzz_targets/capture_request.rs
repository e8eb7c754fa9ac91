//! `POST /v1/captures` bodies: a capture request reads or is refused (bad JSON, or a value
//! such as an unknown solver), never panics; what reads and passes its checks writes to
//! JSON that reads back the same.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigd::record::CaptureRequest;

fuzz_target!(|data: &[u8]| {
    let Ok(r) = CaptureRequest::from_json(data) else {
        return;
    };
    if r.validate().is_err() {
        return;
    }
    let json = serde_json::to_vec(&r).expect("a request writes");
    let back = CaptureRequest::from_json(&json).expect("what was written reads");
    assert_eq!(back, r, "{}", String::from_utf8_lossy(&json));
});
