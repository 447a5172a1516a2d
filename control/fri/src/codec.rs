//! Bit-exact codec of the FRI 1.0 datagrams (KRC2lr ↔ remote PC), written from the field lists
//! in `../shared/reference/fri-lwr4.md`: little-endian, f32 floats, natural 4-byte alignment,
//! 916-byte measurement (KRC → PC, id 0x2006) and 376-byte command (PC → KRC, id 0x1005).
//!
//! Encoding writes into a caller-owned fixed array and decoding reads from a byte slice: no
//! allocation, usable in the 1 ms loop.

use thiserror::Error;

pub const JOINTS: usize = 7;
pub const KRL_ARRAY: usize = 16;
pub const CART_FRAME: usize = 12;
pub const CART_VEC: usize = 6;

pub const MSR_SIZE: usize = 916;
pub const CMD_SIZE: usize = 376;
pub const MSR_ID: u16 = 0x2006;
pub const CMD_ID: u16 = 0x1005;
pub const DEFAULT_PORT: u16 = 49938;

/// `cmdFlags` bits.
pub mod flags {
    pub const JNTPOS: u32 = 0x0001;
    pub const JNTTRQ: u32 = 0x0004;
    pub const JNTSTIFF: u32 = 0x0010;
    pub const JNTDAMP: u32 = 0x0020;
    pub const CARTPOS: u32 = 0x0100;
    pub const TCPFT: u32 = 0x0400;
    pub const CARTSTIFF: u32 = 0x1000;
    pub const CARTDAMP: u32 = 0x2000;
    /// The torque recipe: joint impedance with stiffness 0 and an additional torque.
    pub const TORQUE_RECIPE: u32 = JNTPOS | JNTSTIFF | JNTTRQ;
}

/// Interface state (`intf.state`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FriState {
    Off,
    Monitor,
    Command,
    Unknown(u16),
}

impl FriState {
    pub fn from_wire(v: u16) -> Self {
        match v {
            0 => Self::Off,
            1 => Self::Monitor,
            2 => Self::Command,
            other => Self::Unknown(other),
        }
    }
    pub fn to_wire(self) -> u16 {
        match self {
            Self::Off => 0,
            Self::Monitor => 1,
            Self::Command => 2,
            Self::Unknown(v) => v,
        }
    }
}

/// Link quality (`intf.quality`): UNACCEPTABLE forbids commanding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub enum FriQuality {
    Unacceptable,
    Bad,
    Ok,
    Perfect,
}

impl FriQuality {
    /// The quality a wire value means. A value the protocol does not define (> 3) is taken as
    /// UNACCEPTABLE: an unknown quality must never allow commanding.
    pub fn from_wire(v: u16) -> Self {
        match v {
            1 => Self::Bad,
            2 => Self::Ok,
            3 => Self::Perfect,
            _ => Self::Unacceptable,
        }
    }

    /// Whether `v` is one of the four qualities FRI defines.
    pub fn is_defined(v: u16) -> bool {
        v <= 3
    }
    pub fn to_wire(self) -> u16 {
        self as u16
    }
}

/// Active KRC control strategy (`robot.control`).
pub mod control_mode {
    pub const OTHER: u16 = 0;
    pub const POSITION: u16 = 1;
    pub const CART_IMP: u16 = 2;
    pub const JNT_IMP: u16 = 3;
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Header {
    pub send_seq: u16,
    pub refl_seq: u16,
    pub packet_size: u16,
    pub datagram_id: u16,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct KrlData {
    pub real: [f32; KRL_ARRAY],
    pub int: [i32; KRL_ARRAY],
    pub bools: u16,
    pub fill: u16,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InterfaceStatistics {
    pub answer_rate: f32,
    pub latency: f32,
    pub jitter: f32,
    pub miss_rate: f32,
    pub miss_counter: u32,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InterfaceState {
    pub timestamp: f32,
    pub state: u16,
    pub quality: u16,
    pub desired_msr_sample_time: f32,
    pub desired_cmd_sample_time: f32,
    pub safety_limits: f32,
    pub stat: InterfaceStatistics,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FriRobotState {
    pub power: u16,
    pub control: u16,
    pub error: u16,
    pub warning: u16,
    pub temperature: [f32; JOINTS],
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotData {
    pub msr_jnt_pos: [f32; JOINTS],
    pub msr_cart_pos: [f32; CART_FRAME],
    pub cmd_jnt_pos: [f32; JOINTS],
    pub cmd_jnt_pos_fri_offset: [f32; JOINTS],
    pub cmd_cart_pos: [f32; CART_FRAME],
    pub cmd_cart_pos_fri_offset: [f32; CART_FRAME],
    pub msr_jnt_trq: [f32; JOINTS],
    pub est_ext_jnt_trq: [f32; JOINTS],
    pub est_ext_tcp_ft: [f32; CART_VEC],
    /// 6×7 row-major, rows X Y Z RZ RY RX, frame $STIFFNESS.TASKFRAME.
    pub jacobian: [f32; 42],
    /// 7×7 row-major.
    pub mass_matrix: [f32; 49],
    /// Gravity torques (Nm; the vendor comment says m/s², it is torque).
    pub gravity: [f32; JOINTS],
}

impl Default for RobotData {
    fn default() -> Self {
        Self {
            msr_jnt_pos: [0.0; JOINTS],
            msr_cart_pos: [0.0; CART_FRAME],
            cmd_jnt_pos: [0.0; JOINTS],
            cmd_jnt_pos_fri_offset: [0.0; JOINTS],
            cmd_cart_pos: [0.0; CART_FRAME],
            cmd_cart_pos_fri_offset: [0.0; CART_FRAME],
            msr_jnt_trq: [0.0; JOINTS],
            est_ext_jnt_trq: [0.0; JOINTS],
            est_ext_tcp_ft: [0.0; CART_VEC],
            jacobian: [0.0; 42],
            mass_matrix: [0.0; 49],
            gravity: [0.0; JOINTS],
        }
    }
}

/// Measurement datagram, KRC → remote (916 B).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MsrPacket {
    pub head: Header,
    pub krl: KrlData,
    pub intf: InterfaceState,
    pub robot: FriRobotState,
    pub data: RobotData,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotCommand {
    pub cmd_flags: u32,
    pub jnt_pos: [f32; JOINTS],
    pub cart_pos: [f32; CART_FRAME],
    pub add_jnt_trq: [f32; JOINTS],
    pub add_tcp_ft: [f32; CART_VEC],
    pub jnt_stiffness: [f32; JOINTS],
    pub jnt_damping: [f32; JOINTS],
    pub cart_stiffness: [f32; CART_VEC],
    pub cart_damping: [f32; CART_VEC],
}

/// Command datagram, remote → KRC (376 B).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CmdPacket {
    pub head: Header,
    pub krl: KrlData,
    pub cmd: RobotCommand,
}

/// Why a datagram was refused.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum FriDecodeError {
    #[error("datagram is {found} bytes, an FRI {kind} datagram is exactly {expected}")]
    WrongSize {
        kind: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("datagramId 0x{found:04x} at byte 6, expected 0x{expected:04x} ({kind})")]
    WrongId {
        kind: &'static str,
        expected: u16,
        found: u16,
    },
    #[error("header packetSize {found} at byte 4, expected {expected} ({kind})")]
    WrongPacketSize {
        kind: &'static str,
        expected: u16,
        found: u16,
    },
}

/// Little-endian cursor over a fixed byte buffer.
struct Writer<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn u16(&mut self, v: u16) {
        self.buf[self.at..self.at + 2].copy_from_slice(&v.to_le_bytes());
        self.at += 2;
    }
    fn u32(&mut self, v: u32) {
        self.buf[self.at..self.at + 4].copy_from_slice(&v.to_le_bytes());
        self.at += 4;
    }
    fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    fn f32s(&mut self, v: &[f32]) {
        for &x in v {
            self.f32(x);
        }
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn u16(&mut self) -> u16 {
        let v = u16::from_le_bytes([self.buf[self.at], self.buf[self.at + 1]]);
        self.at += 2;
        v
    }
    fn u32(&mut self) -> u32 {
        let b = &self.buf[self.at..self.at + 4];
        self.at += 4;
        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }
    fn i32(&mut self) -> i32 {
        self.u32() as i32
    }
    fn f32(&mut self) -> f32 {
        f32::from_bits(self.u32())
    }
    fn f32s<const L: usize>(&mut self) -> [f32; L] {
        let mut out = [0.0; L];
        for x in &mut out {
            *x = self.f32();
        }
        out
    }
}

fn write_header(w: &mut Writer, h: &Header) {
    w.u16(h.send_seq);
    w.u16(h.refl_seq);
    w.u16(h.packet_size);
    w.u16(h.datagram_id);
}

fn read_header(r: &mut Reader) -> Header {
    Header {
        send_seq: r.u16(),
        refl_seq: r.u16(),
        packet_size: r.u16(),
        datagram_id: r.u16(),
    }
}

fn write_krl(w: &mut Writer, k: &KrlData) {
    w.f32s(&k.real);
    for &v in &k.int {
        w.i32(v);
    }
    w.u16(k.bools);
    w.u16(k.fill);
}

fn read_krl(r: &mut Reader) -> KrlData {
    let real = r.f32s::<KRL_ARRAY>();
    let mut int = [0i32; KRL_ARRAY];
    for v in &mut int {
        *v = r.i32();
    }
    KrlData {
        real,
        int,
        bools: r.u16(),
        fill: r.u16(),
    }
}

fn check_header(buf: &[u8], kind: &'static str, size: usize, id: u16) -> Result<(), FriDecodeError> {
    if buf.len() != size {
        return Err(FriDecodeError::WrongSize {
            kind,
            expected: size,
            found: buf.len(),
        });
    }
    let packet_size = u16::from_le_bytes([buf[4], buf[5]]);
    let datagram_id = u16::from_le_bytes([buf[6], buf[7]]);
    if datagram_id != id {
        return Err(FriDecodeError::WrongId {
            kind,
            expected: id,
            found: datagram_id,
        });
    }
    if packet_size as usize != size {
        return Err(FriDecodeError::WrongPacketSize {
            kind,
            expected: size as u16,
            found: packet_size,
        });
    }
    Ok(())
}

impl MsrPacket {
    /// Encode into `out` (the header's size and id are written as given).
    pub fn encode(&self, out: &mut [u8; MSR_SIZE]) {
        let mut w = Writer { buf: out, at: 0 };
        write_header(&mut w, &self.head);
        write_krl(&mut w, &self.krl);
        let i = &self.intf;
        w.f32(i.timestamp);
        w.u16(i.state);
        w.u16(i.quality);
        w.f32(i.desired_msr_sample_time);
        w.f32(i.desired_cmd_sample_time);
        w.f32(i.safety_limits);
        w.f32(i.stat.answer_rate);
        w.f32(i.stat.latency);
        w.f32(i.stat.jitter);
        w.f32(i.stat.miss_rate);
        w.u32(i.stat.miss_counter);
        let s = &self.robot;
        w.u16(s.power);
        w.u16(s.control);
        w.u16(s.error);
        w.u16(s.warning);
        w.f32s(&s.temperature);
        let d = &self.data;
        w.f32s(&d.msr_jnt_pos);
        w.f32s(&d.msr_cart_pos);
        w.f32s(&d.cmd_jnt_pos);
        w.f32s(&d.cmd_jnt_pos_fri_offset);
        w.f32s(&d.cmd_cart_pos);
        w.f32s(&d.cmd_cart_pos_fri_offset);
        w.f32s(&d.msr_jnt_trq);
        w.f32s(&d.est_ext_jnt_trq);
        w.f32s(&d.est_ext_tcp_ft);
        w.f32s(&d.jacobian);
        w.f32s(&d.mass_matrix);
        w.f32s(&d.gravity);
        debug_assert_eq!(w.at, MSR_SIZE);
    }

    /// Decode a measurement datagram; refuses wrong sizes and ids.
    pub fn decode(buf: &[u8]) -> Result<MsrPacket, FriDecodeError> {
        check_header(buf, "MSR", MSR_SIZE, MSR_ID)?;
        let mut r = Reader { buf, at: 0 };
        let head = read_header(&mut r);
        let krl = read_krl(&mut r);
        let intf = InterfaceState {
            timestamp: r.f32(),
            state: r.u16(),
            quality: r.u16(),
            desired_msr_sample_time: r.f32(),
            desired_cmd_sample_time: r.f32(),
            safety_limits: r.f32(),
            stat: InterfaceStatistics {
                answer_rate: r.f32(),
                latency: r.f32(),
                jitter: r.f32(),
                miss_rate: r.f32(),
                miss_counter: r.u32(),
            },
        };
        let robot = FriRobotState {
            power: r.u16(),
            control: r.u16(),
            error: r.u16(),
            warning: r.u16(),
            temperature: r.f32s(),
        };
        let data = RobotData {
            msr_jnt_pos: r.f32s(),
            msr_cart_pos: r.f32s(),
            cmd_jnt_pos: r.f32s(),
            cmd_jnt_pos_fri_offset: r.f32s(),
            cmd_cart_pos: r.f32s(),
            cmd_cart_pos_fri_offset: r.f32s(),
            msr_jnt_trq: r.f32s(),
            est_ext_jnt_trq: r.f32s(),
            est_ext_tcp_ft: r.f32s(),
            jacobian: r.f32s(),
            mass_matrix: r.f32s(),
            gravity: r.f32s(),
        };
        debug_assert_eq!(r.at, MSR_SIZE);
        Ok(MsrPacket {
            head,
            krl,
            intf,
            robot,
            data,
        })
    }

    pub fn state(&self) -> FriState {
        FriState::from_wire(self.intf.state)
    }

    pub fn quality(&self) -> FriQuality {
        FriQuality::from_wire(self.intf.quality)
    }

    /// Drives powered and no drive error (libraries test `power != 0`).
    pub fn drives_on(&self) -> bool {
        self.robot.power != 0 && self.robot.error == 0
    }

    /// Name of the first non-finite float the controller would read, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        let d = &self.data;
        let fields: [(&'static str, &[f32]); 5] = [
            ("data.msrJntPos", &d.msr_jnt_pos),
            ("data.msrJntTrq", &d.msr_jnt_trq),
            ("data.estExtJntTrq", &d.est_ext_jnt_trq),
            ("data.massMatrix", &d.mass_matrix),
            ("data.gravity", &d.gravity),
        ];
        fields
            .iter()
            .find(|(_, v)| v.iter().any(|x| !x.is_finite()))
            .map(|(name, _)| *name)
    }
}

impl CmdPacket {
    pub fn encode(&self, out: &mut [u8; CMD_SIZE]) {
        let mut w = Writer { buf: out, at: 0 };
        write_header(&mut w, &self.head);
        write_krl(&mut w, &self.krl);
        let c = &self.cmd;
        w.u32(c.cmd_flags);
        w.f32s(&c.jnt_pos);
        w.f32s(&c.cart_pos);
        w.f32s(&c.add_jnt_trq);
        w.f32s(&c.add_tcp_ft);
        w.f32s(&c.jnt_stiffness);
        w.f32s(&c.jnt_damping);
        w.f32s(&c.cart_stiffness);
        w.f32s(&c.cart_damping);
        debug_assert_eq!(w.at, CMD_SIZE);
    }

    pub fn decode(buf: &[u8]) -> Result<CmdPacket, FriDecodeError> {
        check_header(buf, "CMD", CMD_SIZE, CMD_ID)?;
        let mut r = Reader { buf, at: 0 };
        let head = read_header(&mut r);
        let krl = read_krl(&mut r);
        let cmd = RobotCommand {
            cmd_flags: r.u32(),
            jnt_pos: r.f32s(),
            cart_pos: r.f32s(),
            add_jnt_trq: r.f32s(),
            add_tcp_ft: r.f32s(),
            jnt_stiffness: r.f32s(),
            jnt_damping: r.f32s(),
            cart_stiffness: r.f32s(),
            cart_damping: r.f32s(),
        };
        debug_assert_eq!(r.at, CMD_SIZE);
        Ok(CmdPacket { head, krl, cmd })
    }
}

/// The byte-order self test of the FRI headers: u32 0x40490FDB is π as f32, bytes DB 0F 49 40.
pub const BYTE_ORDER_CHECK: u32 = 0x4049_0FDB;
