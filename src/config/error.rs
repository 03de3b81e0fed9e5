//! Configuration errors. Each names the file, the line and the key.

/// Why a rig, scenario or terrain file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}:{line}: TOML syntax: {message}")]
    Syntax { file: String, line: usize, message: String },
    #[error("{file}:{line}: missing key `{key}`")]
    Missing { file: String, line: usize, key: String },
    #[error("{file}:{line}: unknown key `{key}`")]
    Unknown { file: String, line: usize, key: String },
    #[error("{file}:{line}: `{key}`: unit is \"{found}\", expected \"{expected}\"")]
    WrongUnit { file: String, line: usize, key: String, found: String, expected: String },
    #[error("{file}:{line}: `{key}`: expected {expected}, found {found}")]
    WrongType { file: String, line: usize, key: String, expected: String, found: String },
    #[error("{file}:{line}: `{key}` = {value}: {why}")]
    NonPhysical { file: String, line: usize, key: String, value: String, why: String },
    #[error("{file}:{line}: `{key}`: \"{name}\" is not one of: {choices}")]
    UnknownName { file: String, line: usize, key: String, name: String, choices: String },
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
}
