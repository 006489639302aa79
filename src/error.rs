//! The crate's error as the command line sees it: every failure is either bad input (arguments,
//! files, models: exit code 2, nothing written) or a failure while running (exit code 1). Domain
//! modules keep their own precise error types; this is where they meet the exit codes.

/// A failure of a command, with the exit code it maps to.
#[derive(Debug)]
pub enum Error {
    /// Bad arguments, files or models: exit code 2.
    BadInput(String),
    /// Something failed while running: exit code 1.
    Runtime(String),
}

impl Error {
    /// Bad input, from any error or message.
    pub fn bad(e: impl std::fmt::Display) -> Self {
        Error::BadInput(e.to_string())
    }
    /// A failure while running, from any error or message.
    pub fn runtime(e: impl std::fmt::Display) -> Self {
        Error::Runtime(e.to_string())
    }
    /// The process exit code: 2 for bad input, 1 for a runtime failure.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::BadInput(_) => 2,
            Error::Runtime(_) => 1,
        }
    }
    /// The one-line message.
    pub fn message(&self) -> &str {
        match self {
            Error::BadInput(m) | Error::Runtime(m) => m,
        }
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.message())
    }
}
