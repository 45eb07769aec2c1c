//! The `aranet` command line.

fn main() -> anyhow::Result<()> {
    Ok(())
}
