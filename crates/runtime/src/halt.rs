//! Why a role's loop stopped before its run's end, as one type for every role
//! that has a run: the run's own end (a safe stop, a stop, a shutdown), or an
//! error of the cell's wire, which ends the role at once.

use deltacell_msgs::CellError;

use crate::RoleError;

/// How a run's cycles stopped early: `End` with how the run ends (`E`, the
/// role's own), or `Wire` with the error (`W`) that ends the role.
#[derive(Debug)]
pub enum Halt<E, W> {
    /// The run ends this way; the role goes on to the next.
    End(E),
    /// The cell's wire failed: the role ends, without the run's end.
    Wire(W),
}

impl<E, W: From<CellError>> From<CellError> for Halt<E, W> {
    fn from(e: CellError) -> Self {
        Self::Wire(e.into())
    }
}

impl<E, W: From<RoleError>> From<RoleError> for Halt<E, W> {
    fn from(e: RoleError) -> Self {
        Self::Wire(e.into())
    }
}

deltacell_msgs::from_iceoryx2_errors!(impl<E, W> Halt<E, W> where W: From<CellError>);

#[cfg(test)]
mod tests {
    use super::*;

    /// `?` on an iceoryx2 call in a role's loop gives a wire halt that says what
    /// was being done.
    #[test]
    fn an_iceoryx2_error_is_a_wire_halt_naming_the_call() {
        let e = iceoryx2::port::LoanError::OutOfMemory;
        let h: Halt<(), RoleError> = e.into();
        match h {
            Halt::Wire(w) => assert!(w.to_string().contains("loaning a sample"), "{w}"),
            Halt::End(()) => panic!("an iceoryx2 error is not a run's end"),
        }
    }
}
