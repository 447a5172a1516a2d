//! Fuzz the FRI decoders with arbitrary datagrams. Invariants: never panics; anything other
//! than exactly 916 (MSR) / 376 (CMD) bytes with the right datagramId and packetSize is refused;
//! an accepted datagram re-encodes to exactly its own bytes (every field is read, none is
//! invented); the PC side's answer to an accepted measurement never carries a non-finite torque.
#![no_main]

use libfuzzer_sys::fuzz_target;
use trocar_fri::codec::{CmdPacket, MsrPacket, CMD_ID, CMD_SIZE, MSR_ID, MSR_SIZE};
use trocar_fri::remote::FriRemote;

fuzz_target!(|data: &[u8]| {
    match MsrPacket::decode(data) {
        Ok(msr) => {
            assert_eq!(data.len(), MSR_SIZE);
            assert_eq!(msr.head.datagram_id, MSR_ID);
            let mut out = [0u8; MSR_SIZE];
            msr.encode(&mut out);
            assert_eq!(&out[..], data);
            let torque = [f64::NAN, 1.0, -1.0, 0.0, f64::INFINITY, 1e3, -1e3];
            let cmd = FriRemote::new().answer(&msr, &torque);
            assert!(cmd.cmd.add_jnt_trq.iter().all(|t| t.is_finite()));
        }
        Err(_) => assert!(
            data.len() != MSR_SIZE
                || u16::from_le_bytes([data[6], data[7]]) != MSR_ID
                || u16::from_le_bytes([data[4], data[5]]) as usize != MSR_SIZE
        ),
    }
    if let Ok(cmd) = CmdPacket::decode(data) {
        assert_eq!(data.len(), CMD_SIZE);
        assert_eq!(cmd.head.datagram_id, CMD_ID);
        let mut out = [0u8; CMD_SIZE];
        cmd.encode(&mut out);
        assert_eq!(&out[..], data);
    }
});
