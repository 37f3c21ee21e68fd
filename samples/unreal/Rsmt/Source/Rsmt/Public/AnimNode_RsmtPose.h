#pragma once

#include "CoreMinimal.h"
#include "Animation/AnimNodeBase.h"
#include "RsmtCharacterComponent.h"
#include "AnimNode_RsmtPose.generated.h"

/// AnimGraph source node "rsmt Pose": the pose of the owner's URsmtCharacterComponent. Bones the
/// model drives get its local rotations (and the hips its position); the others keep the
/// reference pose. The snapshot is copied on the game thread (PreUpdate), evaluation runs on
/// any thread.
USTRUCT(BlueprintInternalUseOnly)
struct RSMT_API FAnimNode_RsmtPose : public FAnimNode_Base
{
	GENERATED_BODY()

	virtual void Initialize_AnyThread(const FAnimationInitializeContext& Context) override {}
	virtual void CacheBones_AnyThread(const FAnimationCacheBonesContext& Context) override {}
	virtual void Update_AnyThread(const FAnimationUpdateContext& Context) override {}
	virtual void Evaluate_AnyThread(FPoseContext& Output) override;
	virtual bool HasPreUpdate() const override { return true; }
	virtual void PreUpdate(const UAnimInstance* InAnimInstance) override;

private:
	FRsmtPoseSnapshot Snap;
};
