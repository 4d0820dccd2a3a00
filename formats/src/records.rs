//! Bounds-checked parsing of the few MCAP records the reader needs. Every length read from
//! the file is checked against the bytes actually there before anything is allocated, so a
//! hostile file yields an error, never a huge allocation or a panic.

/// MCAP magic, at the start and the end of a file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode + u64 length that precede every record body.
pub(crate) const RECORD_PREFIX: u64 = 9;
/// Footer record (prefix + 8 + 8 + 4 bytes).
pub(crate) const FOOTER_RECORD: u64 = RECORD_PREFIX + 20;
/// Bytes of a Message record before its payload: prefix, channel id, sequence, log and
/// publish time.
pub(crate) const MESSAGE_OVERHEAD: u64 = RECORD_PREFIX + 2 + 4 + 8 + 8;

/// MCAP opcodes.
pub(crate) mod op {
    pub const FOOTER: u8 = 0x02;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const DATA_END: u8 = 0x0F;
}

/// A little-endian cursor over a record body. Errors are short texts; callers add the file
/// and offset.
pub(crate) struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Cursor { buf, pos: 0 }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub(crate) fn bytes(&mut self, n: u64) -> Result<&'a [u8], String> {
        let n_usize = usize::try_from(n).map_err(|_| format!("length {n} does not fit"))?;
        if n_usize > self.remaining() {
            return Err(format!(
                "field of {n} bytes runs past the end of its record ({} bytes left)",
                self.remaining()
            ));
        }
        let out = &self.buf[self.pos..self.pos + n_usize];
        self.pos += n_usize;
        Ok(out)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let b = self.bytes(N as u64)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }

    pub(crate) fn u8(&mut self) -> Result<u8, String> {
        Ok(self.array::<1>()?[0])
    }
    pub(crate) fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    pub(crate) fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    pub(crate) fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    /// MCAP string: u32 byte length, UTF-8.
    pub(crate) fn string(&mut self) -> Result<String, String> {
        let n = self.u32()?;
        let b = self.bytes(u64::from(n))?;
        String::from_utf8(b.to_vec()).map_err(|_| "string is not UTF-8".to_string())
    }
    /// u32-length-prefixed byte block (MCAP arrays and maps).
    pub(crate) fn block(&mut self) -> Result<Cursor<'a>, String> {
        let n = self.u32()?;
        Ok(Cursor::new(self.bytes(u64::from(n))?))
    }
    /// One record (opcode, body) from the cursor position.
    pub(crate) fn record(&mut self) -> Result<(u8, &'a [u8]), String> {
        let op = self.u8()?;
        let len = self.u64()?;
        Ok((op, self.bytes(len)?))
    }
}

/// A Channel record (metadata skipped).
pub(crate) struct ChannelRecord {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
}

pub(crate) fn parse_channel(body: &[u8]) -> Result<ChannelRecord, String> {
    let mut c = Cursor::new(body);
    let id = c.u16()?;
    let _schema_id = c.u16()?;
    let topic = c.string()?;
    let message_encoding = c.string()?;
    Ok(ChannelRecord {
        id,
        topic,
        message_encoding,
    })
}

/// The fixed part of a Message record and its payload.
pub(crate) struct MessageRecord<'a> {
    pub channel_id: u16,
    pub log_time: u64,
    pub data: &'a [u8],
}

pub(crate) fn parse_message(body: &[u8]) -> Result<MessageRecord<'_>, String> {
    let mut c = Cursor::new(body);
    let channel_id = c.u16()?;
    let _sequence = c.u32()?;
    let log_time = c.u64()?;
    let _publish_time = c.u64()?;
    let rest = c.remaining() as u64;
    Ok(MessageRecord {
        channel_id,
        log_time,
        data: c.bytes(rest)?,
    })
}

/// A Chunk record: header fields and the (compressed) records.
pub(crate) struct ChunkRecord<'a> {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: String,
    pub records: &'a [u8],
}

pub(crate) fn parse_chunk(body: &[u8]) -> Result<ChunkRecord<'_>, String> {
    let mut c = Cursor::new(body);
    let _start = c.u64()?;
    let _end = c.u64()?;
    let uncompressed_size = c.u64()?;
    let uncompressed_crc = c.u32()?;
    let compression = c.string()?;
    let n = c.u64()?;
    let records = c.bytes(n)?;
    Ok(ChunkRecord {
        uncompressed_size,
        uncompressed_crc,
        compression,
        records,
    })
}

/// A Chunk Index record (fields the reader uses).
pub(crate) struct ChunkIndexRecord {
    pub chunk_start_offset: u64,
    pub chunk_length: u64,
    pub message_index_length: u64,
    pub uncompressed_size: u64,
}

pub(crate) fn parse_chunk_index(body: &[u8]) -> Result<ChunkIndexRecord, String> {
    let mut c = Cursor::new(body);
    let _start = c.u64()?;
    let _end = c.u64()?;
    let chunk_start_offset = c.u64()?;
    let chunk_length = c.u64()?;
    let _message_index_offsets = c.block()?;
    let message_index_length = c.u64()?;
    let _compression = c.string()?;
    let _compressed_size = c.u64()?;
    let uncompressed_size = c.u64()?;
    Ok(ChunkIndexRecord {
        chunk_start_offset,
        chunk_length,
        message_index_length,
        uncompressed_size,
    })
}

/// A Message Index record: channel and (log time, offset in the uncompressed chunk) pairs.
pub(crate) fn parse_message_index(body: &[u8]) -> Result<(u16, Vec<(u64, u64)>), String> {
    let mut c = Cursor::new(body);
    let channel_id = c.u16()?;
    let mut entries = c.block()?;
    // The block length was checked against the record, so this capacity is bounded by it.
    let mut out = Vec::with_capacity(entries.remaining() / 16);
    while entries.remaining() > 0 {
        let log_time = entries.u64()?;
        let offset = entries.u64()?;
        out.push((log_time, offset));
    }
    Ok((channel_id, out))
}

/// The Footer record: summary start and CRC.
pub(crate) struct Footer {
    pub summary_start: u64,
    pub summary_crc: u32,
}

pub(crate) fn parse_footer(body: &[u8]) -> Result<Footer, String> {
    let mut c = Cursor::new(body);
    let summary_start = c.u64()?;
    let _summary_offset_start = c.u64()?;
    let summary_crc = c.u32()?;
    Ok(Footer {
        summary_start,
        summary_crc,
    })
}
