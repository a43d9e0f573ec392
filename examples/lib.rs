//! Runnable examples of universal6d; see the `[[example]]` files beside this one.
