//! Bytes to [`Message`]s and back. The only module that names bincode:
//! replacing it with another bincode-compatible crate changes this file alone.
//!
//! An encoded message is a 4-byte header, `b"AM"` then [`PROTOCOL_VERSION`]
//! as a little-endian `u16`, followed by the bincode (standard
//! configuration: little-endian, variable-length integers) encoding of the
//! [`Message`]. The header is read first, so a message of another version is
//! refused as such whatever its body.
//!
//! Decoding never panics and never allocates more than its input's size
//! allows: the caller's byte limit is checked before anything is read, and
//! bincode itself is capped at [`MAX_MESSAGE_BYTES`] of claimed memory.

use crate::wire::{Message, PROTOCOL_VERSION};

/// The first two bytes of every message.
pub const MAGIC: [u8; 2] = *b"AM";

/// The header's length.
pub const HEADER_BYTES: usize = 4;

/// The largest message any process decodes: far above the largest real
/// message (an announcement for a few hundred resources), far below harm.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;

type Config = bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Varint,
    bincode::config::Limit<MAX_MESSAGE_BYTES>,
>;

fn config() -> Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Why a payload was not a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("payload of {len} bytes is over the limit of {limit} bytes")]
    TooLarge { len: usize, limit: usize },
    #[error("payload of {len} bytes is shorter than the {HEADER_BYTES}-byte header")]
    Truncated { len: usize },
    #[error("payload starts with {found:?}, not the magic bytes \"AM\"")]
    BadMagic { found: [u8; 2] },
    #[error("payload has protocol version {found}, expected {expected}")]
    Version { found: u16, expected: u16 },
    #[error("payload body is malformed: {0}")]
    Malformed(String),
    #[error("payload has {extra} bytes after the message")]
    TrailingBytes { extra: usize },
    #[error("message is invalid: {0}")]
    Invalid(String),
}

/// Why a message could not be encoded (only a message over
/// [`MAX_MESSAGE_BYTES`] can fail).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot encode the message: {0}")]
pub struct EncodeError(String);

/// Encodes `message` with its header.
pub fn encode(message: &Message) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    let body =
        bincode::serde::encode_to_vec(message, config()).map_err(|e| EncodeError(e.to_string()))?;
    out.extend_from_slice(&body);
    if out.len() > MAX_MESSAGE_BYTES {
        return Err(EncodeError(format!(
            "{} bytes is over the limit of {MAX_MESSAGE_BYTES}",
            out.len()
        )));
    }
    Ok(out)
}

/// Decodes one message of at most `limit` bytes (capped at
/// [`MAX_MESSAGE_BYTES`]) and validates it ([`Message::validate`]).
pub fn decode(bytes: &[u8], limit: usize) -> Result<Message, DecodeError> {
    let limit = limit.min(MAX_MESSAGE_BYTES);
    if bytes.len() > limit {
        return Err(DecodeError::TooLarge {
            len: bytes.len(),
            limit,
        });
    }
    if bytes.len() < HEADER_BYTES {
        return Err(DecodeError::Truncated { len: bytes.len() });
    }
    let found = [bytes[0], bytes[1]];
    if found != MAGIC {
        return Err(DecodeError::BadMagic { found });
    }
    let version = u16::from_le_bytes([bytes[2], bytes[3]]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::Version {
            found: version,
            expected: PROTOCOL_VERSION,
        });
    }
    let body = &bytes[HEADER_BYTES..];
    let (message, used): (Message, usize) = bincode::serde::decode_from_slice(body, config())
        .map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if used != body.len() {
        return Err(DecodeError::TrailingBytes {
            extra: body.len() - used,
        });
    }
    message.validate().map_err(DecodeError::Invalid)?;
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::market::{MarketStep, MarketTotals, ResourceMarket};
    use crate::prices::Prices;
    use crate::wire::*;
    use crate::{Bid, BidKind, Grant, Health, PublicAttributes};

    fn samples() -> Vec<Message> {
        vec![
            Message::Announce(Announce {
                step: 3,
                round: 1,
                ask: Ask::Iterative(BidKind::Regret),
                free: vec![0, 2, 3],
                granted: vec![Grant {
                    patient: 4,
                    resource: 1,
                }],
            }),
            Message::Answer(Answer {
                step: 3,
                round: 1,
                patient: 5,
                bids: vec![Bid {
                    patient: 5,
                    resource: 2,
                    amount: 1.25,
                }],
                more: false,
                attributes: Some(PublicAttributes {
                    arrival: 5,
                    health: Health::Critical,
                    criticality: 1.5,
                }),
            }),
            Message::Allocation(Allocation {
                step: 3,
                grants: vec![Grant {
                    patient: 0,
                    resource: 3,
                }],
            }),
            Message::Finish(Finish {
                steps: 80,
                collector: true,
            }),
            Message::Handover(Handover {
                patient: 2,
                reports: vec![Report {
                    patient: 2,
                    step: 9,
                    reward: -5.0,
                    health: Health::Sick,
                    discharged: false,
                }],
            }),
            Message::Collected(Collected {
                patient: 2,
                held: 40,
            }),
            Message::Farewell(Farewell {
                patient: 2,
                steps: 80,
            }),
            Message::Report(Report {
                patient: 2,
                step: 9,
                reward: -5.0,
                health: Health::Sick,
                discharged: false,
            }),
            Message::Register(Register {
                claim: 3,
                nonce: u64::MAX,
                run: RunCheck {
                    ward: [7; 32],
                    patients: 8,
                    resources: 4,
                    pathway_length: 4,
                    horizon: 80,
                },
            }),
            Message::Registration(Registration::Refused {
                reason: "patient 3 is taken".to_string(),
                retry: true,
            }),
            Message::Registration(Registration::Accepted {
                patient: 3,
                history: History::new(11, [(0, 1), (4, 0), (10, 3)]),
            }),
            Message::Registration(Registration::Accepted {
                patient: 3,
                history: History::new(2, [(1, 2)]).with_market(MarketTotals {
                    steps: 2,
                    bids: vec![3, 0],
                    grants: vec![2, 0],
                }),
            }),
            Message::Market(market_sample()),
            Message::Prices(prices_sample()),
            Message::Demand(Demand {
                step: 3,
                round: 2,
                patient: 1,
                uses: vec![0.0, 1.0, 0.25, 0.1 + 0.2],
            }),
            Message::Registration(Registration::Accepted {
                patient: 1,
                history: History::new(4, []).with_prices(Some(prices_sample().prices)),
            }),
        ]
    }

    /// A round of step 3's solve over two steps of two resources, with
    /// prices no decimal writes exactly: the codec carries them bit for bit.
    fn prices_sample() -> PriceRound {
        PriceRound {
            step: 3,
            round: 2,
            prices: Prices {
                from: 3,
                m: 2,
                prices: vec![0.0, 1.0 / 3.0, f64::MIN_POSITIVE, 7.5],
            },
            last: false,
        }
    }

    fn market_sample() -> Market {
        Market {
            step: 1,
            resources: MarketStep {
                resources: vec![
                    ResourceMarket {
                        bids: 2,
                        grants: 1,
                        winning: Some(-3),
                    },
                    ResourceMarket::default(),
                ],
            },
            totals: MarketTotals {
                steps: 2,
                bids: vec![3, 0],
                grants: vec![2, 0],
            },
        }
    }

    #[test]
    fn every_message_round_trips() {
        for m in samples() {
            let bytes = encode(&m).expect("encode");
            assert_eq!(decode(&bytes, MAX_MESSAGE_BYTES), Ok(m.clone()), "{m:?}");
        }
    }

    /// The fullest handover, of reports at their widest, fits one message;
    /// one more report is refused by name.
    #[test]
    fn a_full_handover_fits_and_a_longer_one_is_refused() {
        let widest = Report {
            patient: u32::MAX,
            step: u32::MAX,
            reward: f64::MIN,
            health: Health::Critical,
            discharged: true,
        };
        let mut handover = Handover {
            patient: u32::MAX,
            reports: vec![widest; HANDOVER_REPORTS],
        };
        let bytes = encode(&Message::Handover(handover.clone())).expect("encode");
        assert!(bytes.len() < MAX_MESSAGE_BYTES, "{} bytes", bytes.len());
        assert!(decode(&bytes, MAX_MESSAGE_BYTES).is_ok());
        handover.reports.push(handover.reports[0].clone());
        let err = Message::Handover(handover)
            .validate()
            .expect_err("too long");
        assert!(err.contains("1001 reports"), "{err}");
    }

    #[test]
    fn every_truncation_is_an_error() {
        for m in samples() {
            let bytes = encode(&m).expect("encode");
            for len in 0..bytes.len() {
                assert!(
                    decode(&bytes[..len], MAX_MESSAGE_BYTES).is_err(),
                    "{m:?} at {len}"
                );
            }
        }
    }

    /// Each bad payload and the error it must give.
    #[test]
    fn bad_payloads_give_typed_errors() {
        let good = encode(&samples()[3]).expect("encode");
        let mut wrong_version = good.clone();
        wrong_version[2] = 9;
        let mut trailing = good.clone();
        trailing.push(0);
        let nan = encode(&Message::Report(Report {
            patient: 0,
            step: 0,
            reward: f64::NAN,
            health: Health::Sick,
            discharged: false,
        }))
        .expect("encode");
        let foreign = encode(&Message::Answer(Answer {
            step: 0,
            round: 0,
            patient: 1,
            bids: vec![Bid {
                patient: 2,
                resource: 0,
                amount: 1.0,
            }],
            more: false,
            attributes: None,
        }))
        .expect("encode");
        // A history whose bitmap does not cover its steps.
        let short_history = encode(&Message::Registration(Registration::Accepted {
            patient: 0,
            history: History {
                logged: 100,
                granted: vec![0xFF],
                resources: vec![0; 8],
                market: MarketTotals::default(),
                prices: None,
            },
        }))
        .expect("encode");
        // A history whose granted steps and resources do not pair up.
        let unpaired_history = encode(&Message::Registration(Registration::Accepted {
            patient: 0,
            history: History {
                resources: vec![1],
                ..History::new(9, [(0, 0), (8, 2)])
            },
        }))
        .expect("encode");
        // Market statistics that grant more than was bid, or whose totals
        // are not of the steps so far.
        let mut m = market_sample();
        m.totals.grants[1] = 1;
        let overgranted = encode(&Message::Market(m)).expect("encode");
        let mut m = market_sample();
        m.totals.steps = 7;
        let wrong_steps = encode(&Message::Market(m)).expect("encode");
        // Prices that are negative, not finite, of a broken shape or of
        // another step; a demand that is not finite.
        let bad_prices = |f: fn(&mut PriceRound)| {
            let mut p = prices_sample();
            f(&mut p);
            encode(&Message::Prices(p)).expect("encode")
        };
        let negative = bad_prices(|p| p.prices.prices[1] = -1.0);
        let infinite = bad_prices(|p| p.prices.prices[0] = f64::INFINITY);
        let ragged = bad_prices(|p| p.prices.prices.push(1.0));
        let elsewhere = bad_prices(|p| p.prices.from = 4);
        let nan_demand = encode(&Message::Demand(Demand {
            step: 0,
            round: 0,
            patient: 0,
            uses: vec![0.5, f64::NAN],
        }))
        .expect("encode");
        // A history whose prices are of a step not yet logged.
        let future_prices = encode(&Message::Registration(Registration::Accepted {
            patient: 0,
            history: History::new(2, []).with_prices(Some(prices_sample().prices)),
        }))
        .expect("encode");
        // A vector whose length prefix claims 2^60 elements.
        let mut huge = good[..HEADER_BYTES].to_vec();
        // `Message::Allocation` (variant 2), step 3, then the grants' length.
        huge.extend_from_slice(&[0x02, 0x03, 0xFD]);
        huge.extend_from_slice(&(1u64 << 60).to_le_bytes());
        type Expected = fn(&DecodeError) -> bool;
        let cases: Vec<(Vec<u8>, usize, Expected)> = vec![
            (vec![0; 200], 100, |e| {
                matches!(e, DecodeError::TooLarge { .. })
            }),
            (vec![b'A'], 100, |e| {
                matches!(e, DecodeError::Truncated { len: 1 })
            }),
            (b"XY\x01\x00\x00".to_vec(), 100, |e| {
                matches!(e, DecodeError::BadMagic { .. })
            }),
            (wrong_version, 100, |e| {
                matches!(
                    e,
                    DecodeError::Version {
                        found: 9,
                        expected: PROTOCOL_VERSION
                    }
                )
            }),
            (trailing, 100, |e| {
                matches!(e, DecodeError::TrailingBytes { extra: 1 })
            }),
            (nan, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (foreign, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (huge, 100, |e| matches!(e, DecodeError::Malformed(_))),
            (short_history, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (unpaired_history, 100, |e| {
                matches!(e, DecodeError::Invalid(_))
            }),
            (overgranted, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (wrong_steps, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (negative, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (infinite, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (ragged, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (elsewhere, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (nan_demand, 100, |e| matches!(e, DecodeError::Invalid(_))),
            (future_prices, 200, |e| matches!(e, DecodeError::Invalid(_))),
        ];
        for (bytes, limit, expected) in cases {
            let err = decode(&bytes, limit).expect_err("must fail");
            assert!(expected(&err), "{bytes:?}: {err}");
        }
    }

    /// Random bodies behind a valid header: decoding must return, never panic.
    #[test]
    fn random_bodies_never_panic() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..20_000 {
            let len = (next() % 64) as usize;
            let mut bytes = vec![b'A', b'M', 1, 0];
            bytes.extend((0..len).map(|_| next() as u8));
            let _ = decode(&bytes, MAX_MESSAGE_BYTES);
        }
    }
}
