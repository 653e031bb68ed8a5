//! The Foxglove view of a run: the scene and every cycle as Foxglove messages, in the
//! recording (`vfd run --record FILE.mcap`) and live (`vfd run --foxglove [ADDR]`,
//! our own server of the Foxglove WebSocket protocol, negotiated as
//! `foxglove.websocket.v1` or under its newer name `foxglove.sdk.v1`, the same
//! messages; see [`LivePublisher`]).
//!
//! ```text
//! control thread ─► Published ─► ring ─► IO thread ─┬─► recorder ring ─► recorder thread:
//!                                                   │     /vf/cycle + ViewEncoder ─► FILE.mcap
//!                                                   └─► live ring ─► live thread:
//!                                                         ViewEncoder ─► one bounded queue
//!                                                         per client ─► its thread, its
//!                                                         socket (WebSocket server)
//! ```
//!
//! # Channels
//!
//! The same channels in the file and on the server (the file has `/vf/cycle` too,
//! [`crate::record`]).
//!
//! | topic | schema | encoding | rate | frame |
//! |---|---|---|---|---|
//! | `/vf/scene` | `foxglove.SceneUpdate` | protobuf | once (file: at the first cycle; live: to every new subscriber) | `ct` |
//! | `/vf/fixture` | `foxglove.SceneUpdate` | protobuf | every [`VIEW_PERIOD_NS`] (20 ms) of record time | `tool`, `robot` |
//! | `/tf` | `foxglove.FrameTransforms` | protobuf | every [`VIEW_PERIOD_NS`] | `robot` → links, `ct`, `tool` |
//! | `/vf/scalars` | `vf.Scalars` (JSON Schema) | json | every cycle | — |
//!
//! * `/vf/scene`: one entity per anatomy mesh (`anatomy/<name>`, a triangle list with
//!   shared vertices and `indices`, in the `ct` frame, metres; critical structures red,
//!   the others bone-coloured, both semi-transparent; metadata `critical`, `margin_m`,
//!   `triangles`) and the path (`path`, a line strip through the spline sampled every
//!   [`PATH_STEP_M`] of arc length, `ct` frame).
//! * `/vf/fixture`: the tool (`tool`: each capsule as a cylinder and two spheres, in
//!   the `tool` frame) and the contact constraints (`constraints`: one arrow per pair
//!   from the surface point along the normal `n_b` to the tool axis, `robot` frame;
//!   coloured by slack from red at 0 to green at the pair search distance; active
//!   constraints opaque and thicker, inactive ones faint).
//! * `/tf`: `robot → ct` (the registered `T_robot_ct` the controller uses), `robot` →
//!   the base link (identity), each link of the base → tool chain from its parent link,
//!   the other posed links from `robot`, and the tool link → `tool` (identity), all from
//!   the forward kinematics of the record's measured joints (`q_measured`), stamped
//!   with the record's time.
//! * `/vf/scalars`: [`scalars::SCALAR_FIELDS`] (tip error, clearance, speeds, timing,
//!   progress, codes), SI units in the names.
//!
//! Every message's log time and every header stamp is the record's `time_ns` (the
//! daemon's `CLOCK_MONOTONIC`), as on `/vf/cycle`, so the channels line up with it.
//!
//! # Opening in Foxglove
//!
//! A recording: File → Open local file. Live: Open connection → Foxglove WebSocket →
//! `ws://127.0.0.1:8765` (`vfd run --foxglove` prints the address). In the 3D panel set the display frame to `robot` (or `ct`),
//! and plot `/vf/scalars.tip_error_m` and friends in a Plot panel.
//!
//! # Decisions
//!
//! * **The `foxglove` crate for the schemas only.** Its message types are the
//!   official protobuf encodings with their descriptors (no hand-written
//!   FileDescriptorSets here); its WebSocket server is not used (it negotiates only
//!   `foxglove.sdk.v1` and brings tokio and about 60 crates): the live server is our
//!   own (`live`: sync `tungstenite`, one thread and one bounded queue per client;
//!   when a client's queue is full its oldest messages are dropped, so a slow or
//!   dead viewer never blocks the thread that publishes). The file stays written by
//!   our own recorder (`mcap` crate): the view's messages are encoded with the
//!   crate's `Encode` and written as extra channels with their schemas.
//! * **Scalars as JSON.** Foxglove has no generic scalar schema and the crate offers
//!   none that fits; one JSON object per cycle with a JSON Schema (`vf.Scalars`) is
//!   plottable field by field and readable without protobuf. Unknown values (no path
//!   projection, no pairs) are `null`.
//! * **Rates.** `/vf/cycle` and `/vf/scalars` every cycle (plots need every cycle);
//!   the 3-D channels every [`VIEW_PERIOD_NS`] = 20 ms of record time (50 Hz, more
//!   than a viewer renders; at 1 kHz every cycle would be 1000 scene updates a
//!   second). The static scene once: in the file at the first cycle (not at time 0,
//!   which would stretch the time line back to the clock's origin); live, to each
//!   client when it subscribes to `/vf/scene` (the client's thread sends it), so
//!   that a viewer connecting late still sees the anatomy.
//! * **Frames.** `robot` is the root (the robot's base link frame, as everywhere in
//!   the daemon); the anatomy and the path are in `ct`, the image frame their files
//!   are in, placed by `T_robot_ct`: what the viewer shows is where the controller
//!   believes the anatomy is (the registered scene), and a registration error shows
//!   as a different `robot → ct`. Link frames carry the URDF link names (a link named
//!   `robot`, `ct` or `tool` becomes `link/<name>`), chained along base → tool so that
//!   the tree reads like the robot. Static entities are `frame_locked`: they follow
//!   their frame's newest transform.
//! * **Nothing on the control thread.** The recorder thread and the live thread build
//!   the messages from their copies of the records; the IO thread pushes those copies
//!   without waiting (a full ring drops and counts).
//! * **Shared vertices.** Meshes go out as triangle lists with `indices` into their
//!   vertex list (TRIDENT: about 100k vertices for 200k triangles), about half the
//!   size of three points per triangle.

mod cycle;
mod file;
mod frames;
mod live;
pub mod scalars;
mod scene;

pub use cycle::{
    FIXTURE_TOPIC, SCENE_TOPIC, TF_TOPIC, VIEW_PERIOD_NS, ViewEncoder, ViewTopic, arrow_constraint,
    fixture_update,
};
pub use file::ViewChannels;
pub use frames::{CT_FRAME, ROBOT_FRAME, TOOL_FRAME, frame_transforms, link_frame_names};
pub use live::{
    CLIENT_BACKLOG, CLIENT_POLL_MS, DEFAULT_LIVE_ADDR, LIVE_RING, LiveError, LivePublisher,
    LiveSummary, LiveView, MAX_CLIENTS, SUBPROTOCOLS, protocol as live_protocol,
};
pub use scalars::{SCALARS_SCHEMA_NAME, SCALARS_TOPIC};
pub use scene::{MeshView, PATH_STEP_M, SceneView};

use std::net::SocketAddr;

/// The view could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// The live server could not start (the address is taken, not local, ...).
    #[error("Foxglove server on {addr}: {message}")]
    Server {
        /// The address asked for.
        addr: SocketAddr,
        /// What failed.
        message: String,
    },
    /// The live server could not start.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// The live view's thread or ring could not be made.
    #[error("Foxglove live view: {0}")]
    Thread(String),
    /// A static message could not be encoded.
    #[error("encoding {topic}: {message}")]
    Encode {
        /// The channel.
        topic: &'static str,
        /// What failed.
        message: String,
    },
}
