//! What crosses a process boundary in a run: every iceoryx2 service by name, payload and limits
//! (`topics`), and which of them leave a host over Zenoh (`hosts`). The message layouts themselves
//! are plain data in `asn_world::msg`, so the search core can use them without a transport.

pub mod hosts;
pub mod topics;
