#include "server/fan_out.h"

#include <atomic>

#include <gtest/gtest.h>

namespace panoloc::server {
namespace {

TEST(FanOutTest, FullQueueKeepsTheNewestAndCountsDrops) {
  FanOut<int> fan_out;
  auto sub = fan_out.Subscribe(3, nullptr);
  for (int i = 0; i < 10; ++i) fan_out.Publish(i);
  int64_t dropped = -1;
  std::optional<int> first = sub->Pop(&dropped);
  ASSERT_TRUE(first.has_value());
  EXPECT_EQ(*first, 7);
  EXPECT_EQ(dropped, 7);
  EXPECT_EQ(sub->Pop(&dropped), 8);
  EXPECT_EQ(dropped, 0);
  EXPECT_EQ(sub->Pop(&dropped), 9);
  EXPECT_FALSE(sub->Pop(&dropped).has_value());
  EXPECT_EQ(fan_out.dropped(), 7);
  EXPECT_EQ(fan_out.published(), 10);
}

TEST(FanOutTest, SlowSubscriberDoesNotAffectAnother) {
  FanOut<int> fan_out;
  auto stalled = fan_out.Subscribe(2, nullptr);
  auto reader = fan_out.Subscribe(2, nullptr);
  for (int i = 0; i < 100; ++i) {
    fan_out.Publish(i);
    EXPECT_EQ(reader->Pop(nullptr), i);
  }
  EXPECT_EQ(reader->dropped_total(), 0);
  EXPECT_EQ(stalled->dropped_total(), 98);
}

TEST(FanOutTest, NotifiesUntilUnsubscribed) {
  FanOut<int> fan_out;
  std::atomic<int> calls{0};
  auto sub = fan_out.Subscribe(4, [&] { ++calls; });
  fan_out.Publish(1);
  fan_out.Publish(2);
  EXPECT_EQ(calls.load(), 2);
  fan_out.Unsubscribe(sub);
  fan_out.Publish(3);
  EXPECT_EQ(calls.load(), 2);
  EXPECT_EQ(fan_out.num_subscribers(), 0);
}

TEST(FanOutTest, CloseMarksSubscriptionsClosedAndNotifies) {
  FanOut<int> fan_out;
  std::atomic<int> calls{0};
  auto sub = fan_out.Subscribe(4, [&] { ++calls; });
  fan_out.Close();
  EXPECT_TRUE(sub->closed());
  EXPECT_EQ(calls.load(), 1);
  fan_out.Publish(1);
  EXPECT_FALSE(sub->Pop(nullptr).has_value());
  EXPECT_TRUE(fan_out.Subscribe(4, nullptr)->closed());
}

}  // namespace
}  // namespace panoloc::server
