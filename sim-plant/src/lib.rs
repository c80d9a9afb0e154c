//! Stage emulation for the controller: continuous-time LTI dynamics with
//! exact zero-order-hold propagation and quadrature encoders whose edges carry
//! the exact crossing time.
#![deny(missing_docs)]
