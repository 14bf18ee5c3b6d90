//! Data: images on disk, sequences of frames with intrinsics (and, where known, ground-truth
//! depth, poses and moving-object masks), snippets and batches, and the built-in synthetic world.
//! [`datasets`] reads KITTI raw, KITTI odometry, DDAD ([`ddad`]) and folders or videos of your
//! own frames into the same [`Sequence`]s; [`augment`] is the training augmentation; [`check`] validates a
//! dataset and lists every problem.
//!
//! # The sequence-folder layout (written by `cbw synth`, read by `cbw train`)
//! ```text
//! DIR/dataset.json            what generated it (synthetic world) — optional for other data
//! DIR/{train,val,test}/SEQ/   one folder per sequence, split by sequence
//!     cam.txt                 3x3 intrinsics matrix in pixels, three rows of three numbers
//!     image/000000.png ...    RGB frames, in order
//!     poses.txt               optional: KITTI odometry format, one camera-to-world 3x4 per frame
//!     depth/000000.png ...    optional: 16-bit PNG depth, metres = value / 256, 0 = no depth
//!     moving/000000.png ...   optional: 8-bit mask, 255 where an object moves independently
//! ```

pub mod augment;
pub mod batch;
pub mod check;
pub mod datasets;
pub mod ddad;
pub mod image_io;
pub mod kitti;
pub mod sequence;
pub mod synthetic;
pub mod synthetic_dataset;
pub mod video;

pub use batch::{HostBatch, SnippetDataset, SnippetRef};
pub use sequence::Sequence;
