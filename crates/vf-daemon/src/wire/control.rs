//! The `control` request-response service: [`Request`] and [`Response`].
//!
//! A client sends one request and waits for one response with the same
//! `request_seq`. The lease protocol as far as the wire goes: `Enable` from a client
//! while no client holds the lease gives it the lease (`Response::lease_holder` = its
//! id); `Disable` from the holder releases it; the daemon also releases it when the
//! holder's commands stop for longer than its watchdog. `Enable`, `SetMode`, `SetPath`
//! and `SetGains` from a client that does not hold a held lease are rejected with
//! [`RejectReason::LeaseHeld`]; `Ping` and `Disable` are always served (a disable from
//! anyone stops the robot).

use iceoryx2::prelude::ZeroCopySend;

use super::codes::{FieldCode, OperatingStateCode, RejectReason, RequestKind, UnknownCode};

/// Version of [`Request`].
pub const REQUEST_VERSION: u32 = 1;
/// Version of [`Response`].
pub const RESPONSE_VERSION: u32 = 1;

/// Index of the admittance gain in [`Request::gains`]: m/(N·s), the tip velocity per
/// newton of handle force (hands-on mode).
pub const GAIN_ADMITTANCE: usize = 0;
/// Index of the teleoperation speed in [`Request::gains`]: m/s at full deflection.
pub const GAIN_TELEOP_SPEED: usize = 1;
/// Index of the admittance ratio `k_r` in [`Request::gains`]: dimensionless, `0..=1` (paper eq. 4).
pub const GAIN_PATH_ATTRACTION: usize = 2;
/// Index of the reserved gain in [`Request::gains`]: must be 0 or NaN.
pub const GAIN_RESERVED: usize = 3;

/// A control request: 64 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::Request::v1")]
#[repr(C)]
pub struct Request {
    /// [`REQUEST_VERSION`].
    pub version: u32,
    /// [`RequestKind`] code (0 is no kind and is rejected).
    pub kind: u32,
    /// The sender's client id (nonzero).
    pub client_id: u64,
    /// Per-client request number, increasing; echoed in the response.
    pub request_seq: u64,
    /// `SetMode`: the [`super::ModeCode`]. Ignored otherwise.
    pub mode: u32,
    /// `SetPath`: the index of the path in the scene's paths. Ignored otherwise.
    pub path_index: u32,
    /// `SetGains`: `[admittance m/(N s), teleop speed m/s, k_r (dimensionless), reserved]`; a NaN
    /// entry leaves that gain unchanged. Ignored otherwise.
    pub gains: [f64; 4],
}
const _: () = assert!(size_of::<Request>() == 64);

impl Request {
    /// All zero but `version`: no kind.
    pub const fn zeroed() -> Self {
        Self {
            version: REQUEST_VERSION,
            kind: 0,
            client_id: 0,
            request_seq: 0,
            mode: 0,
            path_index: 0,
            gains: [0.0; 4],
        }
    }

    /// A request of this kind, gains NaN (unchanged), the rest zero.
    pub const fn new(kind: RequestKind) -> Self {
        let mut r = Self::zeroed();
        r.kind = kind.code();
        r.gains = [f64::NAN; 4];
        r
    }

    /// The kind; an unknown code is an error.
    pub const fn kind(&self) -> Result<RequestKind, UnknownCode> {
        RequestKind::from_code(self.kind)
    }
}
impl_wire_payload!(Request, "vf::Request::v1", REQUEST_VERSION);

/// The answer to a [`Request`]: 80 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::Response::v1")]
#[repr(C)]
pub struct Response {
    /// [`RESPONSE_VERSION`].
    pub version: u32,
    /// 1 accepted, 0 rejected.
    pub accepted: u32,
    /// [`RejectReason`] code (0 when accepted).
    pub reject_reason: u32,
    /// `BadValue`: the [`FieldCode`] of the offending field; 0 otherwise.
    pub field: u32,
    /// The operating state the control thread last published ([`OperatingStateCode`]):
    /// from before the request (an `Enable` shows in the following state records).
    pub operating_state: u32,
    /// The mode after the request ([`super::ModeCode`]).
    pub mode: u32,
    /// The path index after the request.
    pub path_index: u32,
    /// The request's `kind`, echoed.
    pub kind: u32,
    /// The request's `request_seq`, echoed.
    pub request_seq: u64,
    /// The request's `client_id`, echoed.
    pub client_id: u64,
    /// The command lease holder after the request (0 = none).
    pub lease_holder: u64,
    /// Reject detail (see [`RejectReason`]): the lease holder's id, the unknown kind,
    /// an integer bad value, the daemon's version.
    pub detail_u64: u64,
    /// Reject detail: a real bad value (NaN when not used).
    pub detail_f64: f64,
    /// Daemon `CLOCK_MONOTONIC`, ns, when the response was written.
    pub time_ns: u64,
}
const _: () = assert!(size_of::<Response>() == 80);

impl Response {
    /// All zero but `version` (a reject with no reason: not a valid answer).
    pub const fn zeroed() -> Self {
        Self {
            version: RESPONSE_VERSION,
            accepted: 0,
            reject_reason: 0,
            field: 0,
            operating_state: 0,
            mode: 0,
            path_index: 0,
            kind: 0,
            request_seq: 0,
            client_id: 0,
            lease_holder: 0,
            detail_u64: 0,
            detail_f64: f64::NAN,
            time_ns: 0,
        }
    }

    /// An acceptance of `request` (echoes its kind, seq and client id; the daemon's
    /// state fields are left for the caller to fill).
    pub const fn accept(request: &Request) -> Self {
        let mut r = Self::zeroed();
        r.accepted = 1;
        r.kind = request.kind;
        r.request_seq = request.request_seq;
        r.client_id = request.client_id;
        r
    }

    /// A rejection of `request` for `reason` (details and state fields for the caller
    /// to fill).
    pub const fn reject(request: &Request, reason: RejectReason) -> Self {
        let mut r = Self::accept(request);
        r.accepted = 0;
        r.reject_reason = reason.code();
        r
    }

    /// Whether the request was accepted.
    pub const fn is_accepted(&self) -> bool {
        self.accepted != 0
    }

    /// The reject reason; an unknown code is an error.
    pub const fn reason(&self) -> Result<RejectReason, UnknownCode> {
        RejectReason::from_code(self.reject_reason)
    }

    /// The field of a `BadValue` reject; an unknown code is an error.
    pub const fn field(&self) -> Result<FieldCode, UnknownCode> {
        FieldCode::from_code(self.field)
    }

    /// The operating state; an unknown code is an error.
    pub const fn operating_state(&self) -> Result<OperatingStateCode, UnknownCode> {
        OperatingStateCode::from_code(self.operating_state)
    }
}
impl_wire_payload!(Response, "vf::Response::v1", RESPONSE_VERSION);
