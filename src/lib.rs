//! kasumi
