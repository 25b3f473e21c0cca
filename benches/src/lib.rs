//! Criterion benches of octoskill-core live in `benches/`.
