//! The one panic boundary every exported function goes through.

use crate::error::{Error, panic_message};

/// Records a caught panic as the last error and gives the error.
pub fn panic_error(p: &(dyn std::any::Any + Send)) -> Error {
    let e = Error::Panic(panic_message(p));
    super::status::set_last_error(&e);
    e
}

/// Wraps the body of an exported function.
///
/// `ffi_boundary!({ ... })`: the block evaluates to `crate::error::Result<()>`; the function
/// returns `RsmtStatus` (`Ok` on success; on error the matching status, with the message stored
/// for `rsmt_last_error`). A panic becomes `RSMT_STATUS_PANIC` with its message stored.
///
/// `ffi_boundary!(or DEFAULT, { ... })`: the block evaluates to the function's return value; a
/// panic returns `DEFAULT` (and stores the message).
macro_rules! ffi_boundary {
    ($body:block) => {{
        let r = ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(
            || -> $crate::error::Result<()> { $body },
        ));
        match r {
            Ok(Ok(())) => $crate::ffi::status::RsmtStatus::Ok,
            Ok(Err(e)) => {
                $crate::ffi::status::set_last_error(&e);
                $crate::ffi::status::RsmtStatus::from(&e)
            }
            Err(p) => {
                let e = $crate::ffi::panic::panic_error(&*p);
                $crate::ffi::status::RsmtStatus::from(&e)
            }
        }
    }};
    (or $default:expr, $body:block) => {{
        match ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(|| $body)) {
            Ok(v) => v,
            Err(p) => {
                $crate::ffi::panic::panic_error(&*p);
                $default
            }
        }
    }};
}
pub(crate) use ffi_boundary;

#[cfg(test)]
mod tests {
    use crate::error::Error;
    use crate::ffi::status::{RsmtStatus, last_error};

    fn ok() -> RsmtStatus {
        ffi_boundary!({ Ok(()) })
    }
    fn fails() -> RsmtStatus {
        ffi_boundary!({ Err(Error::InvalidArgument("n must be positive".into())) })
    }
    fn panics() -> RsmtStatus {
        ffi_boundary!({
            let v: Vec<u32> = Vec::new();
            let _ = v[3]; // index out of bounds
            Ok(())
        })
    }
    fn panics_with_default() -> u32 {
        ffi_boundary!(or 7, {
            if last_error().len() < 1_000_000 {
                panic!("boom {}", 42);
            }
            1
        })
    }

    #[test]
    fn boundary_maps_results_and_panics() {
        assert_eq!(ok(), RsmtStatus::Ok);
        assert_eq!(fails(), RsmtStatus::InvalidArgument);
        assert_eq!(last_error(), "invalid argument: n must be positive");
        // A success leaves the last error alone.
        assert_eq!(ok(), RsmtStatus::Ok);
        assert_eq!(last_error(), "invalid argument: n must be positive");
        assert_eq!(panics(), RsmtStatus::Panic);
        assert!(
            last_error().starts_with("internal panic: index out of bounds"),
            "{}",
            last_error()
        );
        assert_eq!(panics_with_default(), 7);
        assert_eq!(last_error(), "internal panic: boom 42");
    }
}
